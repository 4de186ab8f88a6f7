//! The printmesh weights file (specified in `weights_format/README.md`): a safetensors
//! container whose `__metadata__` carries the format version and everything needed to rebuild
//! the network and its inputs (model configs, template spec and class table, template
//! subdivision level, preprocessing). Tensor names are the burn module parameter paths.
//!
//! Everything works from bytes, so the browser can load a file it was handed:
//! [`load`] parses and validates, [`apply`] puts the tensors into a freshly initialised module
//! (shapes checked first, nothing half-applied), [`load_network`] does both for [`Network`].
//! Saving reads tensors back synchronously, so [`save`] / [`module_tensors`] are native only;
//! [`save_tensors`] (from a [`TensorMap`]) works everywhere.

pub mod container;
pub mod error;

use std::collections::BTreeMap;

use burn::module::{Module, ModuleMapper, ModuleVisitor, Param};
use burn::tensor::{Bool, Device, Int, Tensor, TensorData};
use serde::{Deserialize, Serialize};

pub use container::{Dtype, TensorF32, TensorMap};
pub use error::WeightsError;

use crate::mesh::ClassTable;
use crate::model::{MeshDecoder, MeshDecoderConfig, UNet3d, UNet3dConfig};
use crate::template::TemplateSpec;
use crate::volume::physical::Resampling;
use crate::volume::preprocess::{Crop, Normalisation};

/// `__metadata__` key holding the format version.
pub const FORMAT_KEY: &str = "printmesh_format";
/// `__metadata__` key holding the JSON-encoded [`WeightsMeta`].
pub const META_KEY: &str = "printmesh";
/// The format version this build writes and reads.
pub const FORMAT_VERSION: &str = "1";

/// Everything the `"printmesh"` metadata string holds.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WeightsMeta {
    /// The networks' configurations.
    pub model: ModelMeta,
    /// The template the decoder deforms.
    pub template: TemplateMeta,
    /// How a scan becomes the network's input.
    pub preprocessing: PreprocessingMeta,
}

/// The configurations of the two networks: enough to initialise them before the tensors
/// are applied.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelMeta {
    /// The U-Net's.
    pub unet: UNetMeta,
    /// The mesh decoder's.
    pub decoder: DecoderMeta,
    /// Whether the decoder was trained. False for weights trained for voxels only (every mesh
    /// loss weight 0: a localiser or a plain segmentation network), whose decoder is still at
    /// its initialisation: they segment, and never give a mesh. Default (and not written when)
    /// true.
    #[serde(default = "mesh_trained_default", skip_serializing_if = "is_true")]
    pub mesh_trained: bool,
}

fn mesh_trained_default() -> bool {
    true
}

fn is_true(v: &bool) -> bool {
    *v
}

/// Mirrors [`UNet3dConfig`] (kept separate so the file format does not drift with the code).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct UNetMeta {
    /// [`UNet3dConfig::in_channels`].
    pub in_channels: usize,
    /// [`UNet3dConfig::classes`]: background + the template's parts.
    pub classes: usize,
    /// [`UNet3dConfig::levels`].
    pub levels: usize,
    /// [`UNet3dConfig::base_channels`].
    pub base_channels: usize,
}

/// Mirrors [`MeshDecoderConfig`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DecoderMeta {
    /// [`MeshDecoderConfig::feature_channels`]: the U-Net's feature channels, summed.
    pub feature_channels: usize,
    /// [`MeshDecoderConfig::stages`].
    pub stages: usize,
    /// [`MeshDecoderConfig::hidden`].
    pub hidden: usize,
    /// [`MeshDecoderConfig::graph_convs`].
    pub graph_convs: usize,
    /// Learned neighbourhood sampling points per vertex (0, the default: off).
    #[serde(default)]
    pub neighbourhood_points: usize,
}

/// The template: rebuilt from its spec at load, so the file stays small.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TemplateMeta {
    /// The spec it is glued from (parts, spheres, walls).
    pub spec: TemplateSpec,
    /// Its class table (parts, then walls); must be the spec's.
    pub classes: ClassTable,
    /// Subdivision level of the template the decoder's first stage works on.
    pub subdivision_level: u32,
    /// The template mesh itself, for a template not built from the spec (the data-based
    /// template of the ablation); its classes are `classes`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mesh: Option<crate::template::data::TemplateMesh>,
}

/// What the network was trained on, so inference prepares a scan the same way.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PreprocessingMeta {
    /// Network input grid `[D, H, W]` in voxels.
    pub grid: [usize; 3],
    /// Intensity normalisation before the network.
    pub normalisation: Normalisation,
    /// Crop margin as a fraction of the crop box extent per axis (`VoxelBox::with_margin`).
    pub crop_margin: f64,
    /// The region the network was trained on: `"labels"` (the labels' box with the margin;
    /// at inference a first pass on the whole scan finds it) or `"full"` (the whole scan).
    #[serde(default)]
    pub crop: Crop,
    /// How a region becomes the grid; files written before physical preprocessing lack the
    /// field and mean `"stretch"`.
    #[serde(default)]
    pub resampling: Resampling,
    /// Smallest and largest organ size over the training cases (mm, the largest side of the
    /// labels' box without margin). A region found in a scan far outside this range is not
    /// the organ; files without it skip that check.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub organ_size_mm: Option<[f64; 2]>,
}

impl UNetMeta {
    /// Bytes of the largest single tensor a forward pass on a `grid` makes: at full
    /// resolution, the decoder's concatenation of the skip and the upsampled features
    /// (2 × base channels), or the logits if there are more classes. Devices have a per-buffer
    /// limit (128 MiB to a few GiB on browsers' WebGPU), which this must fit.
    pub fn largest_tensor_bytes(&self, grid: [usize; 3]) -> u64 {
        let voxels = grid.iter().map(|&n| n as u64).product::<u64>();
        let channels = (2 * self.base_channels)
            .max(self.classes)
            .max(self.in_channels) as u64;
        voxels.saturating_mul(channels).saturating_mul(4)
    }
}

impl From<&UNet3dConfig> for UNetMeta {
    fn from(c: &UNet3dConfig) -> Self {
        Self {
            in_channels: c.in_channels,
            classes: c.classes,
            levels: c.levels,
            base_channels: c.base_channels,
        }
    }
}

impl From<&MeshDecoderConfig> for DecoderMeta {
    fn from(c: &MeshDecoderConfig) -> Self {
        Self {
            feature_channels: c.feature_channels,
            stages: c.stages,
            hidden: c.hidden,
            graph_convs: c.graph_convs,
            neighbourhood_points: c.neighbourhood_points,
        }
    }
}

impl UNetMeta {
    /// The [`UNet3dConfig`] this describes.
    pub fn config(&self) -> UNet3dConfig {
        UNet3dConfig::new(self.in_channels, self.classes)
            .with_levels(self.levels)
            .with_base_channels(self.base_channels)
    }
}

impl DecoderMeta {
    /// The [`MeshDecoderConfig`] this describes.
    pub fn config(&self) -> MeshDecoderConfig {
        MeshDecoderConfig::new(self.feature_channels)
            .with_stages(self.stages)
            .with_hidden(self.hidden)
            .with_graph_convs(self.graph_convs)
            .with_neighbourhood_points(self.neighbourhood_points)
    }
}

/// Limits on the metadata values (checked before anything is allocated, so a hostile file
/// cannot make the loader initialise an enormous network). Mirrored in `config.schema.json`.
pub mod limits {
    /// Largest `model.unet.in_channels`.
    pub const IN_CHANNELS: usize = 16;
    /// Largest `model.unet.classes`.
    pub const CLASSES: usize = 256;
    /// Largest `model.unet.levels`.
    pub const LEVELS: usize = 7;
    /// Largest `model.unet.base_channels`.
    pub const BASE_CHANNELS: usize = 256;
    /// Largest `model.decoder.feature_channels`.
    pub const FEATURE_CHANNELS: usize = 8192;
    /// Largest `model.decoder.stages` ([`crate::limits::MAX_DECODER_STAGES`], what training
    /// allows).
    pub const STAGES: usize = crate::limits::MAX_DECODER_STAGES.usize();
    /// Largest `model.decoder.hidden`.
    pub const HIDDEN: usize = 1024;
    /// Largest `model.decoder.graph_convs`.
    pub const GRAPH_CONVS: usize = 16;
    /// Largest `model.decoder.neighbourhood_points`.
    pub const NEIGHBOURHOOD_POINTS: usize = 64;
    /// Largest side of `preprocessing.grid`.
    pub const GRID: usize = 1024;
}

fn range(field: &'static str, v: usize, lo: usize, hi: usize) -> Result<(), WeightsError> {
    if (lo..=hi).contains(&v) {
        Ok(())
    } else {
        Err(WeightsError::MetadataOutOfRange {
            field,
            reason: format!("{v} is outside {lo}..={hi}"),
        })
    }
}

impl WeightsMeta {
    /// Checks every value against [`limits`] and the grid against the U-Net depth.
    pub fn validate(&self) -> Result<(), WeightsError> {
        let u = &self.model.unet;
        let d = &self.model.decoder;
        range(
            "model.unet.in_channels",
            u.in_channels,
            1,
            limits::IN_CHANNELS,
        )?;
        range("model.unet.classes", u.classes, 1, limits::CLASSES)?;
        range("model.unet.levels", u.levels, 1, limits::LEVELS)?;
        range(
            "model.unet.base_channels",
            u.base_channels,
            1,
            limits::BASE_CHANNELS,
        )?;
        range(
            "model.decoder.feature_channels",
            d.feature_channels,
            1,
            limits::FEATURE_CHANNELS,
        )?;
        if !(1..=limits::STAGES).contains(&d.stages) {
            return Err(WeightsError::MetadataOutOfRange {
                field: "model.decoder.stages",
                reason: format!(
                    "{} is outside 1..={} (printmesh::limits::{})",
                    d.stages,
                    limits::STAGES,
                    crate::limits::MAX_DECODER_STAGES.name
                ),
            });
        }
        range("model.decoder.hidden", d.hidden, 1, limits::HIDDEN)?;
        range(
            "model.decoder.graph_convs",
            d.graph_convs,
            2,
            limits::GRAPH_CONVS,
        )?;
        range(
            "model.decoder.neighbourhood_points",
            d.neighbourhood_points,
            0,
            limits::NEIGHBOURHOOD_POINTS,
        )?;
        let max_level = crate::template::MAX_LEVELS;
        if self.template.subdivision_level > max_level {
            return Err(WeightsError::MetadataOutOfRange {
                field: "template.subdivision_level",
                reason: format!("{} exceeds {max_level}", self.template.subdivision_level),
            });
        }
        // As in training: the last stage's mesh is the template subdivided stages - 1 more
        // times, capped as a template is.
        crate::limits::check_last_decoder_stage(
            self.template.subdivision_level.into(),
            d.stages as u64,
        )
        .map_err(|e| WeightsError::MetadataOutOfRange {
            field: "model.decoder.stages",
            reason: e.to_string(),
        })?;
        let step = 1usize << (u.levels - 1);
        for &g in &self.preprocessing.grid {
            range("preprocessing.grid", g, 1, limits::GRID)?;
            if !g.is_multiple_of(step) {
                return Err(WeightsError::MetadataOutOfRange {
                    field: "preprocessing.grid",
                    reason: format!("{g} is not divisible by 2^(levels-1) = {step}"),
                });
            }
        }
        // The largest tensor a forward pass makes must be a buffer a device can hold.
        let grid = self.preprocessing.grid;
        let elements = self.model.unet.largest_tensor_bytes(grid) / 4;
        crate::limits::MAX_GRID_VOXEL_CHANNELS
            .check(
                "elements of the largest network tensor (grid voxels × channels)",
                elements,
            )
            .map_err(|e| WeightsError::MetadataOutOfRange {
                field: "preprocessing.grid",
                reason: e.to_string(),
            })?;
        let m = self.preprocessing.crop_margin;
        if !(m.is_finite() && (0.0..=1.0).contains(&m)) {
            return Err(WeightsError::MetadataOutOfRange {
                field: "preprocessing.crop_margin",
                reason: format!("{m} is outside [0, 1]"),
            });
        }
        self.check_consistency()?;
        if let Some([lo, hi]) = self.preprocessing.organ_size_mm
            && !(lo.is_finite() && hi.is_finite() && 0.0 < lo && lo <= hi)
        {
            return Err(WeightsError::MetadataOutOfRange {
                field: "preprocessing.organ_size_mm",
                reason: format!("[{lo}, {hi}] must be finite with 0 < lo <= hi"),
            });
        }
        self.preprocessing
            .normalisation
            .check()
            .map_err(|e| WeightsError::MetadataOutOfRange {
                field: "preprocessing.normalisation",
                reason: e.to_string(),
            })?;
        Ok(())
    }

    /// The parts of the file must agree with each other: the class table is the spec's, the
    /// U-Net predicts background + one class per part, and the decoder reads every U-Net
    /// feature channel. A file that breaks these would load and then mislabel or crash.
    fn check_consistency(&self) -> Result<(), WeightsError> {
        let table =
            self.template
                .spec
                .class_table()
                .map_err(|e| WeightsError::MetadataOutOfRange {
                    field: "template.spec",
                    reason: e.to_string(),
                })?;
        if table != self.template.classes {
            return Err(WeightsError::MetadataOutOfRange {
                field: "template.classes",
                reason: format!(
                    "does not match the class table of template.spec (expected {:?})",
                    table.classes.iter().map(|c| &c.name).collect::<Vec<_>>()
                ),
            });
        }
        let parts = table.parts().count();
        let u = &self.model.unet;
        if u.classes != parts + 1 {
            return Err(WeightsError::MetadataOutOfRange {
                field: "model.unet.classes",
                reason: format!(
                    "{} but the template has {parts} parts (+ background = {})",
                    u.classes,
                    parts + 1
                ),
            });
        }
        let features: usize = u.config().feature_channels().iter().sum();
        if self.model.decoder.feature_channels != features {
            return Err(WeightsError::MetadataOutOfRange {
                field: "model.decoder.feature_channels",
                reason: format!(
                    "{} but the U-Net gives {features} feature channels",
                    self.model.decoder.feature_channels
                ),
            });
        }
        Ok(())
    }

    /// The `__metadata__` map of a file carrying this metadata.
    pub fn to_metadata(&self) -> Result<BTreeMap<String, String>, WeightsError> {
        let json = serde_json::to_string(self)
            .map_err(|e| WeightsError::MetadataInvalid(e.to_string()))?;
        Ok(BTreeMap::from([
            (FORMAT_KEY.to_string(), FORMAT_VERSION.to_string()),
            (META_KEY.to_string(), json),
        ]))
    }

    /// Reads and validates the metadata of a parsed file.
    pub fn from_metadata(metadata: &BTreeMap<String, String>) -> Result<Self, WeightsError> {
        let version = metadata
            .get(FORMAT_KEY)
            .ok_or(WeightsError::MissingMetadata(FORMAT_KEY))?;
        if version != FORMAT_VERSION {
            return Err(WeightsError::UnsupportedVersion {
                found: version.clone(),
                supported: FORMAT_VERSION,
            });
        }
        let json = metadata
            .get(META_KEY)
            .ok_or(WeightsError::MissingMetadata(META_KEY))?;
        let meta: WeightsMeta =
            serde_json::from_str(json).map_err(|e| WeightsError::MetadataInvalid(e.to_string()))?;
        meta.validate()?;
        Ok(meta)
    }
}

/// The two trained networks, under the names that prefix their tensor names
/// (`unet.…`, `decoder.…`).
#[derive(Module, Debug)]
pub struct Network {
    /// The voxel stream.
    pub unet: UNet3d,
    /// The mesh stream.
    pub decoder: MeshDecoder,
}

impl ModelMeta {
    /// A freshly initialised network of this configuration (parameters stay lazy until used
    /// or loaded).
    pub fn init(&self, device: &Device) -> Network {
        Network {
            unet: self.unet.config().init(device),
            decoder: self.decoder.config().init(device),
        }
    }
}

/// Serialises tensors with `meta` into a weights file.
pub fn save_tensors(
    tensors: &TensorMap,
    meta: &WeightsMeta,
    dtype: Dtype,
) -> Result<Vec<u8>, WeightsError> {
    meta.validate()?;
    container::write(tensors, &meta.to_metadata()?, dtype)
}

/// Reads every float parameter of `module` (synchronously: native only) under its path name.
#[cfg(not(target_arch = "wasm32"))]
pub fn module_tensors<M: Module>(module: &M) -> Result<TensorMap, WeightsError> {
    struct Reader {
        path: Vec<String>,
        out: TensorMap,
        error: Option<WeightsError>,
    }
    impl Reader {
        fn fail(&mut self, reason: &str) {
            if self.error.is_none() {
                self.error = Some(WeightsError::Parameter {
                    name: self.path.join("."),
                    reason: reason.into(),
                });
            }
        }
    }
    impl ModuleVisitor for Reader {
        fn enter_module(&mut self, name: &str, _container_type: &str) {
            self.path.push(name.to_string());
        }
        fn exit_module(&mut self, _name: &str, _container_type: &str) {
            self.path.pop();
        }
        fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
            let name = self.path.join(".");
            let tensor = param.val();
            let shape = tensor.dims().to_vec();
            let values = tensor
                .try_to_data_as::<f32>()
                .map_err(|e| format!("cannot read: {e:?}"))
                .and_then(|d| {
                    d.as_slice::<f32>()
                        .map(<[f32]>::to_vec)
                        .map_err(|e| format!("cannot read: {e:?}"))
                });
            match values {
                Ok(values) => {
                    if self.out.insert(name, TensorF32 { shape, values }).is_some() {
                        self.fail("two parameters have this name");
                    }
                }
                Err(reason) => self.fail(&reason),
            }
        }
        fn visit_int<const D: usize>(&mut self, _param: &Param<Tensor<D, Int>>) {
            self.fail("integer parameters are not supported by the weights format");
        }
        fn visit_bool<const D: usize>(&mut self, _param: &Param<Tensor<D, Bool>>) {
            self.fail("bool parameters are not supported by the weights format");
        }
    }
    let mut reader = Reader {
        path: Vec::new(),
        out: TensorMap::new(),
        error: None,
    };
    module.visit(&mut reader);
    match reader.error {
        Some(e) => Err(e),
        None => Ok(reader.out),
    }
}

/// Saves a module's parameters with `meta` (native only: reads tensors synchronously).
#[cfg(not(target_arch = "wasm32"))]
pub fn save<M: Module>(
    module: &M,
    meta: &WeightsMeta,
    dtype: Dtype,
) -> Result<Vec<u8>, WeightsError> {
    save_tensors(&module_tensors(module)?, meta, dtype)
}

/// Parses a weights file: container, format version, metadata (validated), tensors as `f32`.
pub fn load(bytes: &[u8]) -> Result<(WeightsMeta, TensorMap), WeightsError> {
    let file = container::parse(bytes)?;
    let meta = WeightsMeta::from_metadata(&file.metadata)?;
    Ok((meta, file.to_tensor_map()))
}

/// Names and shapes of a module's float parameters, without initialising lazy ones.
pub fn module_shapes<M: Module>(module: &M) -> Result<BTreeMap<String, Vec<usize>>, WeightsError> {
    struct Shapes {
        path: Vec<String>,
        out: BTreeMap<String, Vec<usize>>,
        error: Option<WeightsError>,
    }
    impl Shapes {
        fn fail(&mut self, reason: &str) {
            if self.error.is_none() {
                self.error = Some(WeightsError::Parameter {
                    name: self.path.join("."),
                    reason: reason.into(),
                });
            }
        }
    }
    impl ModuleVisitor for Shapes {
        fn enter_module(&mut self, name: &str, _container_type: &str) {
            self.path.push(name.to_string());
        }
        fn exit_module(&mut self, _name: &str, _container_type: &str) {
            self.path.pop();
        }
        fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
            let shape = param.lazy_shape().to_vec();
            if self.out.insert(self.path.join("."), shape).is_some() {
                self.fail("two parameters have this name");
            }
        }
        fn visit_int<const D: usize>(&mut self, _param: &Param<Tensor<D, Int>>) {
            self.fail("integer parameters are not supported by the weights format");
        }
        fn visit_bool<const D: usize>(&mut self, _param: &Param<Tensor<D, Bool>>) {
            self.fail("bool parameters are not supported by the weights format");
        }
    }
    let mut v = Shapes {
        path: Vec::new(),
        out: BTreeMap::new(),
        error: None,
    };
    module.visit(&mut v);
    match v.error {
        Some(e) => Err(e),
        None => Ok(v.out),
    }
}

/// Puts `tensors` into `module`, which must have exactly these parameter names and shapes:
/// everything is checked first (missing, wrong shape, then unexpected, each in name order),
/// so on error nothing was applied. Tensors land on each parameter's own device with its
/// gradient setting.
pub fn apply<M: Module>(module: M, tensors: TensorMap) -> Result<M, WeightsError> {
    let expected = module_shapes(&module)?;
    for (name, shape) in &expected {
        match tensors.get(name) {
            None => {
                return Err(WeightsError::MissingTensor {
                    name: name.clone(),
                    expected: shape.clone(),
                });
            }
            Some(t) if &t.shape != shape => {
                return Err(WeightsError::WrongShape {
                    name: name.clone(),
                    expected: shape.clone(),
                    found: t.shape.clone(),
                });
            }
            Some(t) if t.values.len() != shape.iter().product::<usize>() => {
                return Err(WeightsError::ValueCountMismatch {
                    name: name.clone(),
                    shape: shape.clone(),
                    values: t.values.len(),
                });
            }
            Some(_) => {}
        }
    }
    if let Some(name) = tensors.keys().find(|n| !expected.contains_key(*n)) {
        return Err(WeightsError::UnexpectedTensor { name: name.clone() });
    }

    struct Writer {
        path: Vec<String>,
        tensors: TensorMap,
    }
    impl ModuleMapper for Writer {
        fn enter_module(&mut self, name: &str, _container_type: &str) {
            self.path.push(name.to_string());
        }
        fn exit_module(&mut self, _name: &str, _container_type: &str) {
            self.path.pop();
        }
        fn map_float<const D: usize>(&mut self, param: Param<Tensor<D>>) -> Param<Tensor<D>> {
            // Presence and shape were checked above.
            let Some(t) = self.tensors.remove(&self.path.join(".")) else {
                return param;
            };
            let device = param.lazy_device();
            let tensor = Tensor::<D>::from_data(TensorData::new(t.values, t.shape), &device);
            let id = param.id;
            param.transform_for_load(tensor, id)
        }
    }
    let mut writer = Writer {
        path: Vec::new(),
        tensors,
    };
    Ok(module.map(&mut writer))
}

/// Parses a weights file and builds the [`Network`] it describes on `device`.
pub fn load_network(bytes: &[u8], device: &Device) -> Result<(WeightsMeta, Network), WeightsError> {
    let (meta, tensors) = load(bytes)?;
    let network = apply(meta.model.init(device), tensors)?;
    Ok((meta, network))
}
