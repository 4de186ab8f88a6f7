//! The weights file (weights_format/README.md): bit-exact round trips of a network, the file
//! read by the independent Python `safetensors` package, every malformed input rejected with
//! its own error (never a panic), shape mismatches naming the tensor.
//!
//! Needs `python3 -m pip install safetensors numpy`; without them the test fails and says so.

use std::collections::BTreeMap;
use std::process::Command;

use burn::tensor::{Device, Tensor, TensorData};
use printmesh::template::{Organ, TemplateSpec};
use printmesh::volume::physical::Resampling;
use printmesh::volume::preprocess::{Crop, Normalisation};
use printmesh::weights::container::{self, f16_to_f32, f32_to_f16};
use printmesh::weights::{
    DecoderMeta, Dtype, FORMAT_KEY, META_KEY, ModelMeta, PreprocessingMeta, TemplateMeta,
    TensorF32, TensorMap, UNetMeta, WeightsError, WeightsMeta, apply, load, load_network,
    module_tensors, save, save_tensors,
};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde_json::Value;

const PIP_HINT: &str =
    "install the independent reader: python3 -m pip install safetensors==0.8.0 numpy";

fn meta(base_channels: usize) -> WeightsMeta {
    let spec = TemplateSpec::from_json(Organ::Heart.spec_json()).unwrap();
    let classes = spec.class_table().unwrap();
    WeightsMeta {
        model: ModelMeta {
            unet: UNetMeta {
                in_channels: 1,
                classes: classes.parts().count() + 1,
                levels: 2,
                base_channels,
            },
            decoder: DecoderMeta {
                feature_channels: 3 * base_channels,
                stages: 2,
                hidden: 8,
                graph_convs: 2,
                neighbourhood_points: 0,
            },
            mesh_trained: true,
        },
        template: TemplateMeta {
            spec,
            classes,
            subdivision_level: 1,
            mesh: None,
        },
        preprocessing: PreprocessingMeta {
            grid: [16, 16, 16],
            normalisation: Normalisation::Dataset {
                mean: -100.0,
                std: 400.5,
            },
            crop_margin: 0.1,
            crop: Crop::Full,
            resampling: Default::default(),
            organ_size_mm: None,
        },
    }
}

fn device() -> Device {
    Device::flex()
}

fn saved(dtype: Dtype) -> (WeightsMeta, TensorMap, Vec<u8>) {
    let meta = meta(4);
    let net = meta.model.init(&device());
    let tensors = module_tensors(&net).unwrap();
    let bytes = save(&net, &meta, dtype).unwrap();
    (meta, tensors, bytes)
}

fn bits(t: &TensorMap) -> BTreeMap<String, (Vec<usize>, Vec<u32>)> {
    t.iter()
        .map(|(k, v)| {
            (
                k.clone(),
                (
                    v.shape.clone(),
                    v.values.iter().map(|x| x.to_bits()).collect(),
                ),
            )
        })
        .collect()
}

#[test]
fn network_round_trips_bit_exactly() {
    let _rng = crate::common::burn_rng_shared();
    let (meta, original, bytes) = saved(Dtype::F32);
    assert!(
        original.contains_key("unet.encoder.0.conv1.weight"),
        "{:?}",
        original.keys()
    );
    assert!(original.contains_key("unet.encoder.0.norm1.gamma"));
    assert!(original.contains_key("decoder.stages.1.convs.0.self_weight.bias"));
    assert!(!original.contains_key("decoder.stages.1.convs.0.neighbour_weight.bias"));

    let (meta2, tensors) = load(&bytes).unwrap();
    assert_eq!(meta2, meta);
    assert_eq!(bits(&tensors), bits(&original));

    // Into a fresh network (different random init): every parameter equals the saved one.
    let (_, net) = load_network(&bytes, &device()).unwrap();
    let reloaded = module_tensors(&net).unwrap();
    assert_eq!(bits(&reloaded), bits(&original));

    // And the loaded network computes what the saved one did.
    let fresh = meta.model.init(&device());
    let fresh = apply(fresh, original.clone()).unwrap();
    let x = Tensor::<5>::from_data(
        TensorData::new(
            (0..8 * 8 * 8)
                .map(|i| (i as f32 * 0.37).sin())
                .collect::<Vec<f32>>(),
            [1, 1, 8, 8, 8],
        ),
        &device(),
    );
    let a = net.unet.forward(x.clone()).logits.into_data();
    let b = fresh.unet.forward(x).logits.into_data();
    assert_eq!(a.as_bytes(), b.as_bytes());

    // Saving again gives the same bytes.
    assert_eq!(save(&net, &meta, Dtype::F32).unwrap(), bytes);

    // With learned neighbourhood sampling the offsets layer travels too, and a file without
    // it does not fit that network.
    let mut lns = meta.clone();
    lns.model.decoder.neighbourhood_points = 4;
    let net = lns.model.init(&device());
    let with = save(&net, &lns, Dtype::F32).unwrap();
    let (_, tensors) = load(&with).unwrap();
    let f = lns.model.decoder.feature_channels;
    assert_eq!(
        tensors["decoder.stages.0.neighbourhood.weight"].shape,
        [f + 3, 12]
    );
    let (_, back) = load_network(&with, &device()).unwrap();
    assert_eq!(
        bits(&module_tensors(&back).unwrap()),
        bits(&module_tensors(&net).unwrap())
    );
    let e = apply(lns.model.init(&device()), original.clone())
        .unwrap_err()
        .to_string();
    assert!(e.contains("decoder.stages.0."), "{e}");
}

#[test]
fn f16_round_trip_rounds_each_value_once() {
    let _rng = crate::common::burn_rng_shared();
    let (meta, original, bytes) = saved(Dtype::F16);
    let (meta2, tensors) = load(&bytes).unwrap();
    assert_eq!(meta2, meta);
    for (name, t) in &original {
        let got = &tensors[name];
        assert_eq!(got.shape, t.shape, "{name}");
        for (a, b) in t.values.iter().zip(&got.values) {
            assert_eq!(f16_to_f32(f32_to_f16(*a)).to_bits(), b.to_bits(), "{name}");
            assert!((a - b).abs() <= a.abs() * 1e-3 + 1e-7, "{name}: {a} vs {b}");
        }
    }
}

#[test]
fn f16_conversion_is_ieee() {
    let _rng = crate::common::burn_rng_shared();
    for h in 0..=u16::MAX {
        let f = f16_to_f32(h);
        if f.is_nan() {
            assert!(f16_to_f32(f32_to_f16(f)).is_nan());
        } else {
            assert_eq!(f32_to_f16(f), h, "{h:#06x} -> {f}");
        }
    }
    let cases: [(f32, u16); 10] = [
        (1.0, 0x3c00),
        (-2.0, 0xc000),
        (65504.0, 0x7bff),
        (65520.0, 0x7c00), // rounds up to infinity
        (0.1, 0x2e66),
        (5.960_464_5e-8, 0x0001),
        (2.980_232_2e-8, 0x0000), // exactly half the smallest subnormal: ties to even (0)
        (1e-8, 0x0000),
        (1.000_488_3, 0x3c00), // 1 + 2^-11: tie, to even
        (f32::NEG_INFINITY, 0xfc00),
    ];
    for (f, h) in cases {
        assert_eq!(f32_to_f16(f), h, "{f}");
    }
}

fn fnv1a64(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325u64, |h, &b| {
        (h ^ b as u64).wrapping_mul(0x0000_0100_0000_01b3)
    })
}

fn python_read(bytes: &[u8]) -> Value {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("net.safetensors");
    std::fs::write(&path, bytes).unwrap();
    let out = Command::new("python3")
        .arg("tests/tools/read_safetensors.py")
        .arg(&path)
        .output()
        .unwrap_or_else(|e| panic!("cannot run python3 ({e}): {PIP_HINT}"));
    assert!(
        out.status.success(),
        "tests/tools/read_safetensors.py failed: {}\n{PIP_HINT}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("the reader prints JSON")
}

fn check_with_python(dtype: Dtype) {
    let (meta, _, bytes) = saved(dtype);
    let file = container::parse(&bytes).unwrap();
    let report = python_read(&bytes);

    let md = &report["metadata"];
    assert_eq!(md[FORMAT_KEY], "1");
    let parsed: WeightsMeta = serde_json::from_str(md[META_KEY].as_str().unwrap()).unwrap();
    assert_eq!(parsed, meta);

    let py = report["tensors"].as_object().unwrap();
    let names: Vec<&String> = py.keys().collect();
    let ours: Vec<&String> = file.tensors.iter().map(|t| &t.name).collect();
    assert_eq!(names.len(), ours.len());
    for t in &file.tensors {
        let p = &py[&t.name];
        let want_dtype = match dtype {
            Dtype::F32 => "float32",
            Dtype::F16 => "float16",
        };
        assert_eq!(p["dtype"], want_dtype, "{}", t.name);
        let shape: Vec<usize> = serde_json::from_value(p["shape"].clone()).unwrap();
        assert_eq!(shape, t.shape, "{}", t.name);
        assert_eq!(
            p["fnv1a64"].as_str().unwrap(),
            format!("{:016x}", fnv1a64(t.data)),
            "{}",
            t.name
        );
        let values: Vec<f64> = serde_json::from_value(p["values"].clone()).unwrap();
        let ours = t.to_f32();
        assert_eq!(values.len(), ours.len(), "{}", t.name);
        for (a, b) in values.iter().zip(&ours) {
            assert_eq!((*a as f32).to_bits(), b.to_bits(), "{}", t.name);
        }
        let sum: f64 = ours.iter().map(|&x| x as f64).sum();
        assert!((p["sum"].as_f64().unwrap() - sum).abs() <= 1e-9 * (1.0 + sum.abs()));
    }
}

#[test]
fn python_safetensors_reads_f32_file() {
    let _rng = crate::common::burn_rng_shared();
    check_with_python(Dtype::F32);
}

#[test]
fn python_safetensors_reads_f16_file() {
    let _rng = crate::common::burn_rng_shared();
    check_with_python(Dtype::F16);
}

/// A file from a header string (padded to 8 bytes) and a data section.
fn raw(header: &str, data: &[u8]) -> Vec<u8> {
    let mut h = header.as_bytes().to_vec();
    while !h.len().is_multiple_of(8) {
        h.push(b' ');
    }
    let mut out = (h.len() as u64).to_le_bytes().to_vec();
    out.extend_from_slice(&h);
    out.extend_from_slice(data);
    out
}

fn parse_err(bytes: &[u8]) -> WeightsError {
    container::parse(bytes).expect_err("must be rejected")
}

#[test]
fn container_errors_name_the_problem() {
    let _rng = crate::common::burn_rng_shared();
    use WeightsError::*;
    assert!(matches!(parse_err(&[]), ShortFile { len: 0 }));
    assert!(matches!(parse_err(&[1; 7]), ShortFile { len: 7 }));

    let max = printmesh::limits::MAX_WEIGHTS_HEADER_BYTES.max;
    let mut huge = (max + 1).to_le_bytes().to_vec();
    huge.extend_from_slice(b"{}");
    let e = parse_err(&huge);
    assert!(matches!(e, HeaderTooLarge { .. }));
    assert_eq!(
        e.to_string(),
        format!(
            "safetensors header of {} bytes exceeds the limit of {max} bytes \
             (printmesh::limits::MAX_WEIGHTS_HEADER_BYTES)",
            max + 1
        )
    );
    assert!(matches!(
        parse_err(&u64::MAX.to_le_bytes()),
        HeaderTooLarge { .. }
    ));

    // A JSON config (or any text) given as weights.
    let config = br#"{
  "organ": "heart", "steps": 10 }"#;
    match parse_err(config) {
        TextFile { start } => assert!(start.starts_with("{\n  \"organ\""), "{start:?}"),
        other => panic!("{other:?}"),
    }
    // A real (binary) header length that is merely too long stays "truncated".
    let mut short = 100u64.to_le_bytes().to_vec();
    short.extend_from_slice(b"{}");
    assert!(matches!(
        parse_err(&short),
        HeaderTruncated {
            header_len: 100,
            available: 2
        }
    ));

    for bad in [
        "[1, 2]",
        "{\"a\": ",
        "nope",
        "{} trailing",
        "{\"a\":1, \"a\":2}",
    ] {
        assert!(
            matches!(parse_err(&raw(bad, &[])), HeaderNotJson(_)),
            "{bad}"
        );
    }
    let mut not_utf8 = 8u64.to_le_bytes().to_vec();
    not_utf8.extend_from_slice(&[b'{', 0xff, 0xfe, b'}', b' ', b' ', b' ', b' ']);
    assert!(matches!(parse_err(&not_utf8), HeaderNotJson(_)));

    let e = parse_err(&raw(r#"{"w":{"dtype":"F32","shape":[2]}}"#, &[0; 8]));
    assert!(
        matches!(&e, BadTensorEntry { name, .. } if name == "w"),
        "{e}"
    );
    let e = parse_err(&raw(
        r#"{"w":{"dtype":"F32","shape":[2],"data_offsets":[0,8],"extra":1}}"#,
        &[0; 8],
    ));
    assert!(
        matches!(&e, BadTensorEntry { name, .. } if name == "w"),
        "{e}"
    );
    let e = parse_err(&raw(
        r#"{"w":{"dtype":"F32","shape":[-2],"data_offsets":[0,8]}}"#,
        &[0; 8],
    ));
    assert!(matches!(&e, BadTensorEntry { .. }), "{e}");

    for dtype in ["F64", "BF16", "I64", "f32"] {
        let h = format!(r#"{{"w":{{"dtype":"{dtype}","shape":[1],"data_offsets":[0,8]}}}}"#);
        let e = parse_err(&raw(&h, &[0; 8]));
        assert!(
            matches!(&e, UnknownDtype { name, dtype: d } if name == "w" && d == dtype),
            "{e}"
        );
    }

    let e = parse_err(&raw(
        r#"{"w":{"dtype":"F32","shape":[100],"data_offsets":[0,400]}}"#,
        &[0; 8],
    ));
    assert!(
        matches!(&e, TensorOutOfBounds { name, end: 400, data_len: 8, .. } if name == "w"),
        "{e}"
    );
    let e = parse_err(&raw(
        r#"{"w":{"dtype":"F32","shape":[1],"data_offsets":[8,4]}}"#,
        &[0; 8],
    ));
    assert!(matches!(&e, TensorOutOfBounds { .. }), "{e}");
    let e = parse_err(&raw(
        &format!(
            r#"{{"w":{{"dtype":"F32","shape":[1],"data_offsets":[0,{}]}}}}"#,
            u64::MAX
        ),
        &[0; 8],
    ));
    assert!(matches!(&e, TensorOutOfBounds { .. }), "{e}");

    let e = parse_err(&raw(
        r#"{"w":{"dtype":"F32","shape":[3],"data_offsets":[0,8]}}"#,
        &[0; 8],
    ));
    assert!(
        matches!(&e, TensorSizeMismatch { name, expected: 12, actual: 8, .. } if name == "w"),
        "{e}"
    );

    let e = parse_err(&raw(
        r#"{"a":{"dtype":"F32","shape":[2],"data_offsets":[0,8]},"b":{"dtype":"F32","shape":[2],"data_offsets":[4,12]}}"#,
        &[0; 12],
    ));
    assert!(
        matches!(&e, TensorsOverlap { first, second } if first == "a" && second == "b"),
        "{e}"
    );
    let e = parse_err(&raw(
        r#"{"a":{"dtype":"F32","shape":[2],"data_offsets":[0,8]},"b":{"dtype":"F32","shape":[2],"data_offsets":[0,8]}}"#,
        &[0; 8],
    ));
    assert!(matches!(&e, TensorsOverlap { .. }), "{e}");

    let e = parse_err(&raw(
        r#"{"w":{"dtype":"F32","shape":[1],"data_offsets":[0,4]}}"#,
        &[0; 8],
    ));
    assert!(matches!(e, DataNotCovered { begin: 4, end: 8 }), "{e}");
    let e = parse_err(&raw(
        r#"{"w":{"dtype":"F32","shape":[1],"data_offsets":[4,8]}}"#,
        &[0; 8],
    ));
    assert!(matches!(e, DataNotCovered { begin: 0, end: 4 }), "{e}");

    let big = 1u64 << 40;
    let h = format!(r#"{{"w":{{"dtype":"F32","shape":[{big},{big}],"data_offsets":[0,8]}}}}"#);
    assert!(matches!(parse_err(&raw(&h, &[0; 8])), Overflow { .. }));
    let h = r#"{"w":{"dtype":"F32","shape":[1,1,1,1,1,1,1,1,1],"data_offsets":[0,4]}}"#;
    assert!(matches!(
        parse_err(&raw(h, &[0; 4])),
        RankTooLarge { rank: 9, .. }
    ));

    for md in [r#"{"__metadata__":{"a":1}}"#, r#"{"__metadata__":[]}"#] {
        assert!(
            matches!(parse_err(&raw(md, &[])), MetadataNotStrings(_)),
            "{md}"
        );
    }

    // Valid containers: zero-size tensors, scalars, empty files.
    let file = raw(
        r#"{"z":{"dtype":"F16","shape":[0,3],"data_offsets":[0,0]},"s":{"dtype":"F32","shape":[],"data_offsets":[0,4]}}"#,
        &1.5f32.to_le_bytes(),
    );
    let ok = container::parse(&file).unwrap();
    assert_eq!(ok.tensors.len(), 2);
    assert_eq!(ok.tensors[0].name, "s");
    assert_eq!(ok.tensors[0].to_f32(), vec![1.5]);
    assert!(
        container::parse(&raw("{}", &[]))
            .unwrap()
            .tensors
            .is_empty()
    );
}

fn with_metadata(md: &[(&str, &str)]) -> Vec<u8> {
    let map: BTreeMap<String, String> = md
        .iter()
        .map(|(k, v)| (k.to_string(), v.to_string()))
        .collect();
    container::write(&TensorMap::new(), &map, Dtype::F32).unwrap()
}

#[test]
fn metadata_errors_name_the_problem() {
    let _rng = crate::common::burn_rng_shared();
    use WeightsError::*;
    let good = serde_json::to_string(&meta(4)).unwrap();
    assert!(load(&with_metadata(&[(FORMAT_KEY, "1"), (META_KEY, &good)])).is_ok());
    assert!(matches!(
        load(&with_metadata(&[(META_KEY, &good)])).unwrap_err(),
        MissingMetadata("printmesh_format")
    ));
    assert!(matches!(
        load(&with_metadata(&[(FORMAT_KEY, "1")])).unwrap_err(),
        MissingMetadata("printmesh")
    ));
    let e = load(&with_metadata(&[(FORMAT_KEY, "2"), (META_KEY, &good)])).unwrap_err();
    assert!(
        matches!(&e, UnsupportedVersion { found, .. } if found == "2"),
        "{e}"
    );
    assert!(e.to_string().contains("\"2\""));
    for bad in ["{", "{}", "[]", &good.replace("\"grid\"", "\"grid_size\"")] {
        let e = load(&with_metadata(&[(FORMAT_KEY, "1"), (META_KEY, bad)])).unwrap_err();
        assert!(matches!(e, MetadataInvalid(_)), "{bad}: {e}");
    }
    let mut m = meta(4);
    m.model.unet.base_channels = 1 << 30;
    let text = serde_json::to_string(&m).unwrap();
    let e = load(&with_metadata(&[(FORMAT_KEY, "1"), (META_KEY, &text)])).unwrap_err();
    assert!(
        matches!(
            e,
            MetadataOutOfRange {
                field: "model.unet.base_channels",
                ..
            }
        ),
        "{e}"
    );
    // Parts of the metadata that disagree with each other are named.
    let field_of = |m: &WeightsMeta| match m.validate() {
        Err(MetadataOutOfRange { field, .. }) => field,
        other => panic!("expected an inconsistency, got {other:?}"),
    };
    let mut m = meta(4);
    m.model.unet.classes = 4;
    assert_eq!(field_of(&m), "model.unet.classes");
    let mut m = meta(4);
    m.template.classes.classes[0].name = "LeftVentricle".into();
    assert_eq!(field_of(&m), "template.classes");
    let mut m = meta(4);
    m.template.classes.classes.pop();
    assert_eq!(field_of(&m), "template.classes");
    let mut m = meta(4);
    m.model.decoder.feature_channels += 1;
    assert_eq!(field_of(&m), "model.decoder.feature_channels");
    let mut m = meta(4);
    m.preprocessing.grid = [16, 15, 16];
    assert!(matches!(
        m.validate(),
        Err(MetadataOutOfRange {
            field: "preprocessing.grid",
            ..
        })
    ));
    // Each side of the grid is allowed, but together with the channels the largest tensor
    // would be 1024³ × 512 elements (2 TiB): refused before a model is built.
    let mut m = meta(4);
    m.preprocessing.grid = [1024, 1024, 1024];
    m.model.unet.base_channels = 256;
    m.model.decoder.feature_channels = m.model.unet.config().feature_channels().iter().sum();
    match m.validate() {
        Err(
            e @ MetadataOutOfRange {
                field: "preprocessing.grid",
                ..
            },
        ) => {
            assert!(e.to_string().contains("MAX_GRID_VOXEL_CHANNELS"), "{e}")
        }
        other => panic!("expected the tensor-size limit, got {other:?}"),
    }
    let mut m = meta(4);
    m.preprocessing.organ_size_mm = Some([50.0, 10.0]);
    assert_eq!(field_of(&m), "preprocessing.organ_size_mm");
    let mut m = meta(4);
    m.preprocessing.normalisation = Normalisation::Percentiles { lo: 99.0, hi: 1.0 };
    assert_eq!(field_of(&m), "preprocessing.normalisation");
    let mut m = meta(4);
    m.preprocessing.crop_margin = f64::NAN;
    assert!(save_tensors(&TensorMap::new(), &m, Dtype::F32).is_err());
}

#[test]
fn mismatched_tensors_are_named() {
    let _rng = crate::common::burn_rng_shared();
    use WeightsError::*;
    let (_, tensors, _) = saved(Dtype::F32);
    let other = meta(8).model.init(&device());

    let e = apply(other, tensors.clone()).unwrap_err();
    let msg = e.to_string();
    match &e {
        WrongShape {
            name,
            expected,
            found,
        } => {
            assert_eq!(name, "decoder.stages.0.convs.0.neighbour_weight.weight");
            assert_eq!(expected, &vec![27, 8]);
            assert_eq!(found, &vec![15, 8]);
        }
        e => panic!("{e}"),
    }
    assert!(
        msg.contains("decoder.stages.0.convs.0.neighbour_weight.weight"),
        "{msg}"
    );
    assert!(msg.contains("[27, 8]") && msg.contains("[15, 8]"), "{msg}");

    // A U-Net-only mismatch names the U-Net tensor.
    let mut m = meta(4);
    m.model.unet.in_channels = 2;
    let e = apply(m.model.init(&device()), tensors.clone()).unwrap_err();
    assert!(
        matches!(&e, WrongShape { name, expected, found }
            if name == "unet.encoder.0.conv1.weight" && expected == &vec![4, 2, 3, 3, 3] && found == &vec![4, 1, 3, 3, 3]),
        "{e}"
    );

    let mut missing = tensors.clone();
    missing.remove("unet.head.bias");
    let e = apply(meta(4).model.init(&device()), missing).unwrap_err();
    assert!(
        matches!(&e, MissingTensor { name, expected } if name == "unet.head.bias" && expected.len() == 1),
        "{e}"
    );

    let mut extra = tensors.clone();
    extra.insert(
        "unet.extra.weight".into(),
        TensorF32 {
            shape: vec![1],
            values: vec![0.0],
        },
    );
    let e = apply(meta(4).model.init(&device()), extra).unwrap_err();
    assert!(
        matches!(&e, UnexpectedTensor { name } if name == "unet.extra.weight"),
        "{e}"
    );

    // Through the file: a file with an extra tensor is rejected by load_network.
    let mut extra = tensors.clone();
    extra.insert(
        "decoder.bogus".into(),
        TensorF32 {
            shape: vec![2, 2],
            values: vec![0.0; 4],
        },
    );
    let bytes = save_tensors(&extra, &meta(4), Dtype::F32).unwrap();
    assert!(matches!(
        load_network(&bytes, &device()),
        Err(UnexpectedTensor { .. })
    ));

    let mut bad = tensors;
    bad.insert(
        "x".into(),
        TensorF32 {
            shape: vec![3],
            values: vec![0.0; 2],
        },
    );
    assert!(matches!(
        save_tensors(&bad, &meta(4), Dtype::F32),
        Err(ValueCountMismatch { .. })
    ));
}

#[test]
fn every_prefix_and_mutation_is_rejected_without_panic() {
    let _rng = crate::common::burn_rng_shared();
    // A small but complete file: two tensors and the real metadata.
    let mut tensors = TensorMap::new();
    tensors.insert(
        "a".into(),
        TensorF32 {
            shape: vec![2, 3],
            values: (0..6).map(|i| i as f32).collect(),
        },
    );
    tensors.insert(
        "b".into(),
        TensorF32 {
            shape: vec![1],
            values: vec![-1.0],
        },
    );
    let bytes = save_tensors(&tensors, &meta(4), Dtype::F32).unwrap();
    let (_, back) = load(&bytes).unwrap();
    assert_eq!(back, tensors);
    for n in 0..bytes.len() {
        assert!(load(&bytes[..n]).is_err(), "prefix {n} accepted");
        assert!(
            container::parse(&bytes[..n]).is_err(),
            "prefix {n} accepted"
        );
    }
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    for _ in 0..3000 {
        let mut m = bytes.clone();
        for _ in 0..rng.random_range(1..4) {
            let i = rng.random_range(0..m.len());
            m[i] = rng.random();
        }
        let _ = load(&m);
    }
    // The network file too.
    let (_, _, net_bytes) = saved(Dtype::F16);
    for n in (0..net_bytes.len()).step_by(97) {
        assert!(load(&net_bytes[..n]).is_err(), "prefix {n} accepted");
    }
}

/// The schema (weights_format/config.schema.json) accepts what we write for every organ and
/// normalisation, and rejects what the reader rejects (checked with the `jsonschema` package).
#[test]
fn schema_matches_the_metadata() {
    let _rng = crate::common::burn_rng_shared();
    let dir = tempfile::tempdir().unwrap();
    let mut files = Vec::new();
    let mut expect_ok = Vec::new();
    let mut write = |name: &str, value: Value, ok: bool| {
        let path = dir.path().join(name);
        std::fs::write(&path, serde_json::to_vec(&value).unwrap()).unwrap();
        files.push(path.to_str().unwrap().to_string());
        expect_ok.push(ok);
    };
    let norms = [
        Normalisation::PerInstance,
        Normalisation::None,
        Normalisation::Dataset {
            mean: 0.5,
            std: 2.0,
        },
        Normalisation::Window {
            lo: -200.0,
            hi: 600.0,
        },
        Normalisation::Percentiles { lo: 0.5, hi: 99.5 },
        Normalisation::BodyPercentiles { lo: 0.5, hi: 99.5 },
    ];
    // Every normalisation once, the organs in turn.
    for (i, organ) in (0..norms.len()).map(|i| (i, Organ::ALL[i % Organ::ALL.len()])) {
        let mut m = meta(4);
        m.template.spec = TemplateSpec::from_json(organ.spec_json()).unwrap();
        m.template.classes = m.template.spec.class_table().unwrap();
        m.model.unet.classes = m.template.classes.parts().count() + 1;
        m.preprocessing.normalisation = norms[i];
        m.preprocessing.crop = [Crop::Labels, Crop::Full][i % 2];
        m.preprocessing.resampling = [Resampling::Isotropic, Resampling::Stretch][i % 2];
        m.preprocessing.organ_size_mm = (i % 2 == 0).then_some([90.5, 160.25]);
        m.validate().unwrap();
        write(
            &format!("{}_{i}.json", organ.name()),
            serde_json::to_value(&m).unwrap(),
            true,
        );
    }
    let good = serde_json::to_value(meta(4)).unwrap();
    let mut bad = good.clone();
    bad["preprocessing"]["grid_size"] = bad["preprocessing"]["grid"].take();
    write("renamed.json", bad, false);
    let mut bad = good.clone();
    bad["model"]["unet"]["base_channels"] = Value::from(1 << 30);
    write("huge.json", bad, false);
    let mut bad = good.clone();
    bad["preprocessing"]["normalisation"] = serde_json::json!({"kind": "zscore"});
    write("norm.json", bad, false);
    let mut bad = good;
    bad["template"]["spec"]["parts"][0]["colour"] = serde_json::json!([1, 0]);
    write("colour.json", bad, false);

    let mut args = vec![
        "tests/tools/validate_schema.py".to_string(),
        "weights_format/config.schema.json".to_string(),
    ];
    args.extend(files.iter().cloned());
    let out = Command::new("python3")
        .args(&args)
        .output()
        .unwrap_or_else(|e| panic!("cannot run python3 ({e}): pip install jsonschema"));
    assert!(
        out.status.success(),
        "validate_schema.py failed: {}\npython3 -m pip install jsonschema==4.26.0",
        String::from_utf8_lossy(&out.stderr)
    );
    let report: Value = serde_json::from_slice(&out.stdout).unwrap();
    for (file, ok) in files.iter().zip(expect_ok) {
        let errors = report[file].as_array().unwrap();
        assert_eq!(errors.is_empty(), ok, "{file}: {errors:?}");
        if !ok {
            // The Rust reader rejects it too.
            let text = std::fs::read_to_string(file).unwrap();
            let parsed = serde_json::from_str::<WeightsMeta>(&text)
                .map_err(|e| e.to_string())
                .and_then(|m| m.validate().map_err(|e| e.to_string()));
            assert!(parsed.is_err(), "{file}");
        }
    }
}

/// Files written by the Python `safetensors` package (the fuzz seeds, made with
/// `safetensors.numpy.save_file`) are read correctly: F32, F16 with inf/NaN, empty, scalar.
#[test]
fn reads_files_written_by_python_safetensors() {
    let _rng = crate::common::burn_rng_shared();
    let f32_file = std::fs::read("tests/fuzz/seeds/weights/f32.safetensors").unwrap();
    let c = container::parse(&f32_file).unwrap();
    assert_eq!(c.metadata[FORMAT_KEY], "1");
    let t = c.to_tensor_map();
    assert_eq!(t["unet.head.weight"].shape, vec![2, 3, 1, 1, 1]);
    assert_eq!(
        t["unet.head.weight"].values,
        vec![0.0, 1.0, 2.0, 3.0, 4.0, 5.0]
    );
    assert_eq!(t["unet.head.bias"].values, vec![0.5, -1.0]);
    // Its "printmesh" metadata is a stub: load() says so.
    assert!(matches!(
        load(&f32_file),
        Err(WeightsError::MetadataInvalid(_))
    ));

    let f16_file = std::fs::read("tests/fuzz/seeds/weights/f16_mixed.safetensors").unwrap();
    let c = container::parse(&f16_file).unwrap();
    let a = c.tensors.iter().find(|t| t.name == "a").unwrap();
    assert_eq!(a.dtype, Dtype::F16);
    let v = a.to_f32();
    assert_eq!(&v[..3], &[1.0, 2.0, f32::INFINITY]);
    assert!(v[3].is_nan());
    let t = c.to_tensor_map();
    assert_eq!(t["z"].shape, vec![0, 3]);
    assert!(t["z"].values.is_empty());
    assert_eq!(t["s"].shape, Vec::<usize>::new());
    assert_eq!(t["s"].values, vec![3.0]);
}
