//! Label volume → ONE conforming multi-label surface mesh (ground-truth surfaces, the voxel
//! baseline and the data-based template).
//!
//! The surface is built by multi-label Surface Nets ([`nets`], which cites the papers): one
//! vertex per voxel-corner cell that the boundary passes through (more than one where the
//! labels there would otherwise pinch), one quad per pair of face-adjacent voxels with
//! different labels. Every label pair that meets at a vertex uses that same vertex, so a wall
//! between two parts is one set of faces shared by both closed surfaces: no cracks, no
//! duplicated vertices. The vertices are then relaxed inside their cells, by strata, without
//! shrinking (Taubin λ|μ), and any self-intersection this creates is undone ([`smooth`]); the
//! quads are split into triangles and the whole mesh mapped to world coordinates (RAS mm)
//! with the volume's affine, winding flipped when the affine mirrors.
//!
//! Around it: [`mod@voxelise`] fills a mesh's parts back into a grid (Dice), [`mod@components`] counts
//! floaters and enclosed gaps, [`mod@decimate`] reduces an extracted mesh to a template size.

pub mod components;
pub mod decimate;
pub mod nets;
pub mod smooth;
pub mod voxelise;

use crate::limits::{self, LimitExceeded};
use crate::mesh::classes::is_class_name;
use crate::mesh::{ClassInfo, ClassKind, ClassTable, LabeledMesh, MeshError};
use crate::volume::{LabelVolume, affine_is_invertible};
use glam::{DMat3, DMat4};
use serde::{Deserialize, Serialize};
use std::collections::{BTreeMap, HashSet};

pub use components::{
    ComponentStats, Components, Connectivity, GapStats, components, gaps, label_components,
};
pub use decimate::{DecimateOptions, DecimateStats, decimate};
pub use smooth::{SmoothOptions, SmoothStats};
pub use voxelise::{dice, voxelise, voxelise_part};

/// Why a surface could not be extracted, voxelised or decimated.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum SurfaceError {
    /// The label spec text does not parse (serde's message).
    #[error("label spec is not valid JSON: {0}")]
    Json(String),
    /// The label spec parses but is inconsistent (names, labels, colours).
    #[error("label spec: {0}")]
    Spec(String),
    /// More labels, voxels, faces or touching pairs of labels (walls) than [`crate::limits`]
    /// allows; refused before the surface is built.
    #[error("{0}")]
    Limit(#[from] LimitExceeded),
    /// No voxel has any of the spec's labels.
    #[error(
        "the label volume contains none of the spec's labels {labels:?}: nothing to extract \
         (check that the right label file and spec were given)"
    )]
    NoLabels {
        /// The spec's label values.
        labels: Vec<u16>,
    },
    /// Dimensions, voxel count and affine do not make a usable grid.
    #[error("grid: {0}")]
    Grid(String),
    /// The surface would need more vertices or faces than `u32` indices address.
    #[error(
        "the surface needs {0} vertices or faces, more than 32-bit indices address: crop or downsample the volume"
    )]
    TooLarge(usize),
    /// The class id given is a wall, or no class of the mesh.
    #[error("class {0} is not a part of this mesh")]
    NotAPart(u32),
    /// An invariant of the extraction broke (a bug).
    #[error("internal error in surface extraction ({0}); please report it with the input")]
    Internal(String),
    /// The built or given mesh fails [`LabeledMesh::validate`].
    #[error(transparent)]
    Mesh(#[from] MeshError),
}

/// One modelled label: its voxel value, the part name and colour it becomes.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LabelPart {
    /// The voxel value.
    pub label: u16,
    /// ASCII identifier `[A-Za-z0-9_]+` (a class name).
    pub name: String,
    /// Linear RGB in [0, 1]; a palette colour when left out.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub colour: Option<[f32; 3]>,
}

/// Which label values are parts, and what they are called. Labels not listed (0 included,
/// unless listed) are background: their boundary with a part is that part's outer surface.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LabelSpec {
    /// The parts, in class-id order.
    pub parts: Vec<LabelPart>,
}

/// Distinct colours for parts without one (cycled).
const PALETTE: [[f32; 3]; 10] = [
    [0.84, 0.15, 0.16],
    [0.12, 0.47, 0.71],
    [0.17, 0.63, 0.17],
    [1.00, 0.50, 0.05],
    [0.58, 0.40, 0.74],
    [0.55, 0.34, 0.29],
    [0.89, 0.47, 0.76],
    [0.50, 0.50, 0.50],
    [0.74, 0.74, 0.13],
    [0.09, 0.75, 0.81],
];

impl LabelSpec {
    /// Parses and validates a spec: `{"parts": [{"label": 1, "name": "LV"}, ...]}`.
    pub fn from_json(text: &str) -> Result<Self, SurfaceError> {
        let spec: Self =
            serde_json::from_str(text).map_err(|e| SurfaceError::Json(e.to_string()))?;
        spec.validate()?;
        Ok(spec)
    }

    /// The spec as pretty JSON, readable by [`LabelSpec::from_json`].
    pub fn to_json(&self) -> String {
        serde_json::to_string_pretty(self).unwrap_or_default()
    }

    /// One part per (label value, name), in the given order, palette colours.
    pub fn from_named(parts: &[(u16, &str)]) -> Self {
        let parts = parts
            .iter()
            .map(|&(label, name)| LabelPart {
                label,
                name: name.into(),
                colour: None,
            })
            .collect();
        Self { parts }
    }

    /// One part per distinct value (sorted), named `label_<v>`, palette colours.
    pub fn from_labels(values: impl IntoIterator<Item = u16>) -> Self {
        let set: std::collections::BTreeSet<u16> = values.into_iter().collect();
        let parts = set
            .into_iter()
            .map(|label| LabelPart {
                label,
                name: format!("label_{label}"),
                colour: None,
            })
            .collect();
        Self { parts }
    }

    /// The default spec of a label volume: every non-zero value present (0 is background).
    pub fn from_volume(labels: &LabelVolume) -> Self {
        let mut present = vec![false; 1 << 16];
        for &v in &labels.data {
            present[v as usize] = true;
        }
        Self::from_labels((1..=u16::MAX).filter(|&v| present[v as usize]))
    }

    /// Unique labels and names, valid names and colours, at least one part.
    pub fn validate(&self) -> Result<(), SurfaceError> {
        let err = |m: String| Err(SurfaceError::Spec(m));
        if self.parts.is_empty() {
            return err("no parts: list at least one label in \"parts\"".into());
        }
        // Before the per-part checks: the count alone decides whether this is too much work.
        limits::MAX_SURFACE_LABELS.check("labels to mesh", self.parts.len())?;
        let mut labels = HashSet::new();
        let mut names = HashSet::new();
        for p in &self.parts {
            if !is_class_name(&p.name) {
                return err(format!(
                    "part name {:?} must be non-empty [A-Za-z0-9_]",
                    p.name
                ));
            }
            if !labels.insert(p.label) {
                return err(format!("label {} is listed twice", p.label));
            }
            if !names.insert(p.name.as_str()) {
                return err(format!("part name {:?} is used twice", p.name));
            }
            if let Some(c) = p.colour
                && c.iter().any(|v| !(0.0..=1.0).contains(v))
            {
                return err(format!(
                    "part {}: colour components must lie in [0, 1]",
                    p.name
                ));
            }
        }
        Ok(())
    }

    /// Colour of part `i` (given, or from the palette).
    pub fn colour(&self, i: usize) -> [f32; 3] {
        self.parts
            .get(i)
            .and_then(|p| p.colour)
            .unwrap_or(PALETTE[i % PALETTE.len()])
    }

    /// Slot of every label value: 0 = background, `i + 1` = part `i`.
    fn slot_table(&self) -> Vec<u16> {
        let mut table = vec![0u16; 1 << 16];
        for (i, p) in self.parts.iter().enumerate() {
            table[p.label as usize] = i as u16 + 1;
        }
        table
    }

    /// The label value of the part named `name`.
    pub fn label_of(&self, name: &str) -> Option<u16> {
        self.parts.iter().find(|p| p.name == name).map(|p| p.label)
    }
}

/// Settings of [`extract_with`].
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ExtractOptions {
    /// How the net's vertices are relaxed; default [`SmoothOptions::default`].
    pub smoothing: SmoothOptions,
}

/// What the extraction did, for reports and tests.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct ExtractStats {
    /// Vertices of the mesh.
    pub vertices: usize,
    /// Faces of the net before triangulation: one per face-adjacent voxel pair with
    /// different parts (or a part and background).
    pub quads: usize,
    /// Voxel-corner cells that got more than one vertex: separate sheets through one cell
    /// (e.g. voxels of a label touching only at a corner) or a split pinch.
    pub split_cells: usize,
    /// Vertices where 3+ labels met such that a part would pinch (two cones on one vertex),
    /// split into 2–3 vertices joined by new edges (see [`nets`]).
    pub resolved_pinches: usize,
    /// (vertex, part) pairs where the part's surface still pinches: configurations of 4+
    /// labels in one cell that no split into ≤ 3 vertices resolves (see [`nets`]). The surface
    /// stays closed and oriented there. Counted, not repaired.
    pub non_manifold_vertices: usize,
    /// Mesh edges given an extra vertex because another edge joined the same two vertices
    /// (a label connected across a face diagonal only): see [`nets::build`].
    pub doubled_edges: usize,
    /// Spec parts with no voxel in the volume: they keep their class id but have no faces.
    pub absent_parts: Vec<String>,
    /// What smoothing did.
    pub smoothing: SmoothStats,
}

/// An extracted mesh and the figures of its extraction.
#[derive(Clone, Debug, PartialEq)]
pub struct Extraction {
    /// The surface, in world coordinates (RAS mm).
    pub mesh: LabeledMesh,
    /// Figures of its extraction.
    pub stats: ExtractStats,
}

/// The labelled surface of `labels` in world coordinates with default options: parts in spec
/// order (class id = index in `spec.parts`), then one wall per pair of parts that touch.
pub fn extract(labels: &LabelVolume, spec: &LabelSpec) -> Result<LabeledMesh, SurfaceError> {
    extract_with(labels, spec, &ExtractOptions::default()).map(|e| e.mesh)
}

/// [`extract`] with options and statistics.
pub fn extract_with(
    labels: &LabelVolume,
    spec: &LabelSpec,
    options: &ExtractOptions,
) -> Result<Extraction, SurfaceError> {
    check_labels(labels, spec)?;
    let table = spec.slot_table();
    let slots = labels.data.iter().map(|&v| table[v as usize]).collect();
    extract_slots(labels.dims, slots, labels.affine, spec, options)
}

/// [`extract_with`] on labels the caller no longer needs: they become the slots in place, so
/// the volume costs its 2 bytes a voxel once, not twice (`printmesh surface` at its cap).
pub fn extract_owned(
    mut labels: LabelVolume,
    spec: &LabelSpec,
    options: &ExtractOptions,
) -> Result<Extraction, SurfaceError> {
    check_labels(&labels, spec)?;
    let table = spec.slot_table();
    for v in &mut labels.data {
        *v = table[*v as usize];
    }
    extract_slots(labels.dims, labels.data, labels.affine, spec, options)
}

/// The spec and grid checks, and the memory that scales with the volume (the caller's labels
/// and their slots), decided before any work; what scales with the surface is decided by the
/// count of faces before the net is built.
fn check_labels(labels: &LabelVolume, spec: &LabelSpec) -> Result<(), SurfaceError> {
    spec.validate()?;
    check_grid(labels.dims, labels.data.len(), labels.affine)?;
    limits::MAX_SURFACE_VOXELS.check("voxels of the label volume", labels.data.len())?;
    Ok(())
}

/// The surface of a grid of slots (0 = background, i = `spec.parts[i - 1]`).
fn extract_slots(
    dims: [usize; 3],
    slots: Vec<u16>,
    affine: DMat4,
    spec: &LabelSpec,
    options: &ExtractOptions,
) -> Result<Extraction, SurfaceError> {
    let mut present = vec![false; spec.parts.len() + 1];
    for &s in &slots {
        present[s as usize] = true;
    }
    if !present[1..].iter().any(|&p| p) {
        return Err(SurfaceError::NoLabels {
            labels: spec.parts.iter().map(|p| p.label).collect(),
        });
    }
    let count = count_surface(dims, &slots, spec.parts.len());
    limits::MAX_SURFACE_FACES.check(
        "faces of the surface (voxel faces between different labels)",
        count.faces,
    )?;
    // Every touching pair of labels becomes a wall class.
    limits::MAX_WALLS.check(
        "walls (touching pairs of labels) of the surface",
        count.walls,
    )?;
    let mut net = nets::build(dims, &slots)?;
    let walls = wall_classes(&net, spec.parts.len());
    let smoothing = smooth::smooth(&mut net, &options.smoothing, affine);
    let mesh = assemble(&net, spec, &walls, affine)?;
    let stats = ExtractStats {
        vertices: mesh.num_vertices(),
        quads: net.quads.len(),
        split_cells: net.split_cells,
        resolved_pinches: net.split_pinches,
        non_manifold_vertices: net.non_manifold,
        doubled_edges: net.doubled_edges,
        absent_parts: spec
            .parts
            .iter()
            .zip(&present[1..])
            .filter(|(_, p)| !**p)
            .map(|(p, _)| p.name.clone())
            .collect(),
        smoothing,
    };
    Ok(Extraction { mesh, stats })
}

/// Extract, then decimate to about `target_vertices`: the data-based template (a unified
/// mesh whose walls are shared by construction, built from one subject's labels).
pub fn data_template(
    labels: &LabelVolume,
    spec: &LabelSpec,
    target_vertices: usize,
) -> Result<(LabeledMesh, DecimateStats), SurfaceError> {
    let mesh = extract(labels, spec)?;
    decimate(
        &mesh,
        &DecimateOptions {
            target_vertices,
            ..Default::default()
        },
    )
}

/// Dims and data agree, the affine is finite and invertible (scale-free, as for every
/// volume: [`affine_is_invertible`]), and indices fit the net's types.
pub(crate) fn check_grid(dims: [usize; 3], len: usize, affine: DMat4) -> Result<(), SurfaceError> {
    let count = dims.iter().try_fold(1usize, |n, &d| n.checked_mul(d));
    if dims.contains(&0) || count != Some(len) {
        return Err(SurfaceError::Grid(format!(
            "{len} voxels do not fill dimensions {dims:?}"
        )));
    }
    if dims.iter().any(|&d| d >= i32::MAX as usize / 2) {
        return Err(SurfaceError::Grid(format!(
            "dimensions {dims:?} are too large"
        )));
    }
    if !affine_is_invertible(affine) {
        return Err(SurfaceError::Grid(
            "the voxel-to-world affine is not finite and invertible".into(),
        ));
    }
    Ok(())
}

/// What [`nets::build`] will make of `slots`, counted without building it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
struct SurfaceCount {
    /// Faces of the net: face-adjacent voxel pairs (the grid's outside being slot 0) with
    /// different slots.
    faces: u64,
    /// Distinct pairs of touching non-zero slots: the wall classes.
    walls: usize,
}

/// One pass over the voxels (no allocation beyond a table of slot pairs): the figures that
/// decide the net's size, checked against the limits before it is built.
fn count_surface(dims: [usize; 3], slots: &[u16], parts: usize) -> SurfaceCount {
    let side = parts + 1;
    let mut touching = vec![false; side * side];
    let mut count = SurfaceCount { faces: 0, walls: 0 };
    let mut meet = |s: u16, t: u16| {
        if s != t {
            count.faces += 1;
            if s != 0 && t != 0 {
                let (a, b) = (s.min(t) as usize, s.max(t) as usize);
                count.walls += usize::from(!std::mem::replace(&mut touching[a * side + b], true));
            }
        }
    };
    let [nx, ny, nz] = dims;
    let strides = [1, nx, nx * ny];
    let mut i = 0;
    for z in 0..nz {
        for y in 0..ny {
            for x in 0..nx {
                let s = slots[i];
                for (axis, at) in [x, y, z].into_iter().enumerate() {
                    // The face below (only at the grid's lower side: inside, it is the face
                    // above of the voxel below) and the face above.
                    if at == 0 {
                        meet(0, s);
                    }
                    let t = if at + 1 < dims[axis] {
                        slots[i + strides[axis]]
                    } else {
                        0
                    };
                    meet(s, t);
                }
                i += 1;
            }
        }
    }
    count
}

/// The wall class id of every touching pair of slots `(s, t)`, `s < t`: after the parts, in
/// pair order (their number was checked against [`limits::MAX_WALLS`] by [`count_surface`]).
fn wall_classes(net: &nets::Net, num_parts: usize) -> BTreeMap<(u16, u16), u32> {
    let mut walls: BTreeMap<(u16, u16), u32> = BTreeMap::new();
    for &[s, t] in &net.quad_slots {
        if s != 0 && t != 0 {
            walls.insert((s.min(t), s.max(t)), 0);
        }
    }
    for (k, id) in walls.values_mut().enumerate() {
        *id = (num_parts + k) as u32;
    }
    walls
}

/// Classes, triangles (shorter quad diagonal in world space) and world positions. Quads come
/// from the net oriented from their first slot towards the second; each face is turned to
/// point out of its part (or out of part `a` for a wall), and every face is flipped once more
/// when the affine mirrors.
fn assemble(
    net: &nets::Net,
    spec: &LabelSpec,
    walls: &BTreeMap<(u16, u16), u32>,
    affine: DMat4,
) -> Result<LabeledMesh, SurfaceError> {
    let mut classes: Vec<ClassInfo> = spec
        .parts
        .iter()
        .enumerate()
        .map(|(i, p)| ClassInfo {
            name: p.name.clone(),
            colour: spec.colour(i),
            kind: ClassKind::Part,
            supervised: true,
        })
        .collect();
    for &(s, t) in walls.keys() {
        let (a, b) = (s as usize - 1, t as usize - 1);
        let (ca, cb) = (spec.colour(a), spec.colour(b));
        classes.push(ClassInfo {
            name: format!("{}_{}", spec.parts[a].name, spec.parts[b].name),
            colour: [0, 1, 2].map(|i| 0.5 * (ca[i] + cb[i])),
            kind: ClassKind::Wall {
                a: a as u32,
                b: b as u32,
            },
            supervised: true,
        });
    }
    let positions: Vec<glam::Vec3> = net
        .positions
        .iter()
        .map(|&p| affine.transform_point3(p).as_vec3())
        .collect();
    let mirror = DMat3::from_mat4(affine).determinant() < 0.0;
    let split = net.triangles(affine);
    if split.len() >= u32::MAX as usize {
        return Err(SurfaceError::TooLarge(split.len()));
    }
    let mut triangles = Vec::with_capacity(split.len());
    let mut face_class = Vec::with_capacity(split.len());
    for (tri, q) in split {
        // The quad's normal points from slot s into slot t.
        let (class, keep) = match net.quad_slots[q as usize] {
            [0, 0] => {
                return Err(SurfaceError::Internal(
                    "a quad between two background voxels".into(),
                ));
            }
            [s, 0] => (s as u32 - 1, true),
            [0, t] => (t as u32 - 1, false),
            [s, t] => {
                let wall = walls.get(&(s.min(t), s.max(t)));
                (
                    *wall
                        .ok_or_else(|| SurfaceError::Internal("a wall class is missing".into()))?,
                    s < t,
                )
            }
        };
        triangles.push(if keep != mirror {
            tri
        } else {
            [tri[0], tri[2], tri[1]]
        });
        face_class.push(class);
    }
    Ok(LabeledMesh::new(
        positions,
        triangles,
        face_class,
        ClassTable { classes },
    )?)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spec_parses_defaults_and_rejects_bad_input() {
        let spec = LabelSpec::from_json(r#"{"parts": [{"label": 500, "name": "LV", "colour": [1, 0, 0]}, {"label": 600, "name": "RV"}]}"#)
            .unwrap();
        assert_eq!(spec.parts[1].label, 600);
        assert_eq!(spec.colour(0), [1.0, 0.0, 0.0]);
        assert_eq!(spec.colour(1), PALETTE[1]);
        assert_eq!(spec.label_of("RV"), Some(600));
        assert_eq!(LabelSpec::from_json(&spec.to_json()).unwrap(), spec);
        let d = LabelSpec::from_labels([3, 1, 3]);
        assert_eq!(
            d.parts.iter().map(|p| p.name.as_str()).collect::<Vec<_>>(),
            ["label_1", "label_3"]
        );
        for bad in [
            r#"{"parts": []}"#,
            r#"{"parts": [{"label": 1, "name": "a b"}]}"#,
            r#"{"parts": [{"label": 1, "name": "A"}, {"label": 1, "name": "B"}]}"#,
            r#"{"parts": [{"label": 1, "name": "A"}, {"label": 2, "name": "A"}]}"#,
            r#"{"parts": [{"label": 1, "name": "A", "colour": [2, 0, 0]}]}"#,
        ] {
            assert!(
                matches!(LabelSpec::from_json(bad), Err(SurfaceError::Spec(_))),
                "{bad}"
            );
        }
        assert!(matches!(
            LabelSpec::from_json(r#"{"parts": [{"label": 70000, "name": "A"}]}"#),
            Err(SurfaceError::Json(_))
        ));
        assert!(matches!(
            LabelSpec::from_json(r#"{"part": []}"#),
            Err(SurfaceError::Json(_))
        ));
    }

    #[test]
    fn inconsistent_grids_are_errors_not_panics() {
        let spec = LabelSpec::from_labels([1]);
        let mut v = LabelVolume::new([2, 2, 2], vec![1; 8], DMat4::IDENTITY).unwrap();
        v.data.pop();
        assert!(matches!(extract(&v, &spec), Err(SurfaceError::Grid(_))));
        let mut v = LabelVolume::new([2, 2, 2], vec![1; 8], DMat4::IDENTITY).unwrap();
        v.affine = DMat4::ZERO;
        assert!(matches!(extract(&v, &spec), Err(SurfaceError::Grid(_))));
        v.affine = DMat4::IDENTITY;
        v.affine.x_axis.x = f64::NAN;
        assert!(matches!(extract(&v, &spec), Err(SurfaceError::Grid(_))));
    }

    #[test]
    fn invertibility_is_scale_free() {
        // A 2³ cube of label 1 in 4³ voxels, meshed at 1 mm and at 50 nm (a voxel of
        // 1.25e-13 mm³, below any absolute determinant threshold of 1e-12): the same mesh,
        // scaled.
        let data: Vec<u16> = (0..64)
            .map(|i: usize| {
                u16::from(
                    [i % 4, (i / 4) % 4, i / 16]
                        .iter()
                        .all(|c| (1..3).contains(c)),
                )
            })
            .collect();
        let spec = LabelSpec::from_labels([1]);
        let mm = LabelVolume::new([4, 4, 4], data.clone(), DMat4::IDENTITY).unwrap();
        let s = 5e-5;
        let tiny = LabelVolume::new([4, 4, 4], data, DMat4::from_scale(glam::DVec3::splat(s)));
        let tiny = tiny.expect("50 nm voxels are a valid volume");
        let (a, b) = (extract(&mm, &spec).unwrap(), extract(&tiny, &spec).unwrap());
        assert_eq!(a.triangles, b.triangles);
        for (p, q) in a.positions.iter().zip(&b.positions) {
            assert!(
                (*p * s as f32 - *q).abs().max_element() <= 1e-6 * s as f32,
                "{p} {q}"
            );
        }
        // Axes that do not span 3D space are refused at any scale.
        let mut flat = mm.clone();
        flat.affine.z_axis = flat.affine.x_axis;
        assert!(matches!(extract(&flat, &spec), Err(SurfaceError::Grid(_))));
    }

    #[test]
    fn the_surface_is_counted_as_the_net_builds_it() {
        // Random volumes of up to 5 labels (slots), odd shapes: faces and walls counted in
        // one pass agree with the net.
        let mut seed = 7u64;
        let mut next = || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (seed >> 33) as usize
        };
        for dims in [[1, 1, 1], [3, 1, 2], [5, 4, 3], [7, 6, 5]] {
            for parts in [1usize, 2, 5] {
                let n = dims.iter().product();
                let slots: Vec<u16> = (0..n).map(|_| (next() % (parts + 1)) as u16).collect();
                let count = count_surface(dims, &slots, parts);
                let net = nets::build(dims, &slots).unwrap();
                assert_eq!(count.faces, net.quads.len() as u64, "{dims:?} {parts}");
                assert_eq!(
                    count.walls,
                    wall_classes(&net, parts).len(),
                    "{dims:?} {parts}"
                );
            }
        }
    }

    #[test]
    fn many_walls_and_faces_are_refused_before_the_net() {
        // 200 labels in noise: nearly every pair touches, far over MAX_WALLS.
        let n = 24;
        let mut seed = 1u64;
        let data: Vec<u16> = (0..n * n * n)
            .map(|_| {
                seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1);
                1 + ((seed >> 33) % 200) as u16
            })
            .collect();
        let v = LabelVolume::new([n, n, n], data, DMat4::IDENTITY).unwrap();
        let Err(SurfaceError::Limit(e)) = extract(&v, &LabelSpec::from_volume(&v)) else {
            panic!("200 labels in noise must be refused");
        };
        assert_eq!(e.limit, limits::MAX_WALLS);
        assert!(e.value > 10_000, "{e}");
        // A checkerboard of 146³ voxels: each of its 9.3M voxel faces is a face.
        let n = 146;
        let data = (0..n * n * n)
            .map(|i| ((i % n + (i / n) % n + i / (n * n)) % 2) as u16)
            .collect();
        let v = LabelVolume::new([n, n, n], data, DMat4::IDENTITY).unwrap();
        let Err(SurfaceError::Limit(e)) = extract(&v, &LabelSpec::from_labels([1])) else {
            panic!("a 146³ checkerboard must be refused");
        };
        assert_eq!(e.limit, limits::MAX_SURFACE_FACES);
        // Every voxel of label 1 has six faces, and half of the voxels are label 1.
        assert_eq!(e.value, 6 * (n * n * n / 2) as u64);
    }

    #[test]
    fn extract_owned_equals_extract_with() {
        // Labels 3 and 5 listed, 9 unlisted (background), in noise thresholded into blobs.
        let n = 12;
        let mut seed = 7u64;
        let data: Vec<u16> = (0..n * n * n)
            .map(|_| {
                seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1);
                [0, 3, 5, 9, 5, 3][((seed >> 33) % 6) as usize]
            })
            .collect();
        let v =
            LabelVolume::new([n, n, n], data, DMat4::from_scale(glam::DVec3::splat(0.7))).unwrap();
        let spec = LabelSpec::from_labels([5, 3]);
        let options = ExtractOptions::default();
        let borrowed = extract_with(&v, &spec, &options).unwrap();
        let owned = extract_owned(v, &spec, &options).unwrap();
        assert!(borrowed.mesh.num_faces() > 1000);
        assert_eq!(borrowed.mesh, owned.mesh);
        assert_eq!(borrowed.stats.quads, owned.stats.quads);
    }

    #[test]
    fn a_single_voxel_is_a_closed_cube() {
        let v = LabelVolume::new([1, 1, 1], vec![7], DMat4::IDENTITY).unwrap();
        let opts = ExtractOptions {
            smoothing: SmoothOptions {
                iterations: 0,
                ..Default::default()
            },
        };
        let e = extract_with(&v, &LabelSpec::from_labels([7]), &opts).unwrap();
        assert_eq!(e.mesh.num_vertices(), 8);
        assert_eq!(e.mesh.num_faces(), 12);
        let q = e.mesh.quality();
        assert!(q.is_valid(), "{:?}", q.problems());
        assert!((q.parts[0].volume - 1.0).abs() < 1e-6);
    }
}
