//! Binary glTF 2.0. One buffer holds the vertex positions once and then each class's indices, so
//! the parts and the walls between them reference the very same vertices, and a viewer shows or
//! hides each class as its own node. No NORMAL attribute: a wall vertex belongs to three or more
//! surfaces and has no single normal; viewers compute flat normals when normals are absent.

use super::{ExportError, MeshFormat, check_count, kind_word, triangles_by_class};
use crate::mesh::{ClassKind, LabeledMesh};
use gltf::binary::{Glb, Header};
use gltf::json::accessor::{ComponentType, GenericComponentType, Type};
use gltf::json::buffer::{Target, View};
use gltf::json::material::{PbrBaseColorFactor, PbrMetallicRoughness, StrengthFactor};
use gltf::json::mesh::{Mode, Primitive, Semantic};
use gltf::json::validation::{Checked::Valid, USize64};
use gltf::json::{self, Index};
use serde_json::json;
use std::borrow::Cow;
use std::collections::BTreeMap;

const FORMAT: MeshFormat = MeshFormat::Glb;
/// Matte, non-metallic: reads as tissue and keeps the class colours recognisable.
const ROUGHNESS: f32 = 0.6;
/// GLB header (12 bytes) plus the JSON and BIN chunk headers (8 bytes each).
const GLB_OVERHEAD: u64 = 12 + 8 + 8;

pub(super) fn write(mesh: &LabeledMesh) -> Result<Vec<u8>, ExportError> {
    // Index 0xFFFF_FFFF is the primitive-restart value, which glTF forbids in index data.
    check_count(
        FORMAT,
        "vertices",
        mesh.num_vertices() as u64,
        u64::from(u32::MAX),
    )?;
    // The whole file must fit the GLB header's u32 length; checking the binary part first also
    // bounds every count below by u32, so no glTF index can overflow.
    let bin_len = 12 * (mesh.num_vertices() as u64 + mesh.num_faces() as u64);
    check_count(
        FORMAT,
        "bytes of binary data",
        bin_len,
        u64::from(u32::MAX) - GLB_OVERHEAD,
    )?;

    let (root, bin) = build(mesh)?;
    let json_bytes = root.to_vec().map_err(|e| encode(e.to_string()))?;
    let total = GLB_OVERHEAD + (json_bytes.len() as u64).next_multiple_of(4) + bin.len() as u64;
    check_count(FORMAT, "bytes in the file", total, u64::from(u32::MAX))?;
    let glb = Glb {
        header: Header {
            magic: *b"glTF",
            version: 2,
            length: total as u32,
        },
        json: Cow::Owned(json_bytes),
        bin: (!bin.is_empty()).then_some(Cow::Owned(bin)),
    };
    glb.to_vec().map_err(|e| encode(e.to_string()))
}

fn encode(detail: String) -> ExportError {
    ExportError::Encode {
        format: FORMAT,
        detail,
    }
}

fn raw(value: serde_json::Value) -> Result<json::Extras, ExportError> {
    serde_json::value::to_raw_value(&value)
        .map(Some)
        .map_err(|e| encode(e.to_string()))
}

/// The glTF document and its binary chunk: positions first, then each non-empty class's
/// indices (every piece a multiple of 4 bytes, so every view stays 4-byte aligned).
fn build(mesh: &LabeledMesh) -> Result<(json::Root, Vec<u8>), ExportError> {
    let mut root = json::Root {
        asset: json::Asset {
            generator: Some(format!("printmesh {}", env!("CARGO_PKG_VERSION"))),
            ..Default::default()
        },
        ..Default::default()
    };
    let mut bin = Vec::new();
    let mut nodes = Vec::new();
    // Without faces there is nothing to draw, and a zero-count accessor would be invalid.
    if mesh.num_faces() > 0 {
        let vertex_view = push_view(&mut root, &mut bin, "positions", Target::ArrayBuffer, |b| {
            for p in &mesh.positions {
                for v in p.to_array() {
                    b.extend_from_slice(&v.to_le_bytes());
                }
            }
        });
        // glTF requires min/max on POSITION and the validator checks them against the data
        // exactly, so they are taken from the f32 values themselves.
        let (min, max) = mesh.bounds();
        let (min, max) = (min.to_array(), max.to_array());
        let positions = root.push(json::Accessor {
            buffer_view: Some(vertex_view),
            byte_offset: None,
            count: USize64::from(mesh.num_vertices()),
            component_type: Valid(GenericComponentType(ComponentType::F32)),
            extensions: None,
            extras: None,
            type_: Valid(Type::Vec3),
            min: Some(json!(min)),
            max: Some(json!(max)),
            name: Some("POSITION".into()),
            normalized: false,
            sparse: None,
        });

        let groups = triangles_by_class(mesh);
        for (id, (class, tris)) in mesh.classes.classes.iter().zip(&groups).enumerate() {
            if tris.is_empty() {
                continue;
            }
            let view = push_view(
                &mut root,
                &mut bin,
                &format!("{}_indices", class.name),
                Target::ElementArrayBuffer,
                |b| {
                    for v in tris.iter().flatten() {
                        b.extend_from_slice(&v.to_le_bytes());
                    }
                },
            );
            let indices = root.push(json::Accessor {
                buffer_view: Some(view),
                byte_offset: None,
                count: USize64::from(3 * tris.len()),
                component_type: Valid(GenericComponentType(ComponentType::U32)),
                extensions: None,
                extras: None,
                type_: Valid(Type::Scalar),
                min: None,
                max: None,
                name: Some(format!("{}_indices", class.name)),
                normalized: false,
                sparse: None,
            });
            let is_wall = matches!(class.kind, ClassKind::Wall { .. });
            let [r, g, b] = class.colour;
            let material = root.push(json::Material {
                name: Some(class.name.clone()),
                pbr_metallic_roughness: PbrMetallicRoughness {
                    base_color_factor: PbrBaseColorFactor([r, g, b, 1.0]),
                    metallic_factor: StrengthFactor(0.0),
                    roughness_factor: StrengthFactor(ROUGHNESS),
                    ..Default::default()
                },
                // A wall is seen from inside both of its parts.
                double_sided: is_wall,
                ..Default::default()
            });
            let gltf_mesh = root.push(json::Mesh {
                extensions: None,
                extras: None,
                name: Some(class.name.clone()),
                primitives: vec![Primitive {
                    attributes: BTreeMap::from([(Valid(Semantic::Positions), positions)]),
                    extensions: None,
                    extras: None,
                    indices: Some(indices),
                    material: Some(material),
                    mode: Valid(Mode::Triangles),
                    targets: None,
                }],
                weights: None,
            });
            let mut extras = json!({
                "class_id": id,
                "name": class.name,
                "kind": kind_word(class.kind),
                "supervised": class.supervised,
            });
            if let Some(parts) = mesh.classes.wall_parts(id as u32) {
                extras["parts"] = json!(parts);
            }
            nodes.push(root.push(json::Node {
                mesh: Some(gltf_mesh),
                name: Some(class.name.clone()),
                extras: raw(extras)?,
                ..Default::default()
            }));
        }
        root.push(json::Buffer {
            byte_length: USize64::from(bin.len()),
            name: None,
            uri: None,
            extensions: None,
            extras: None,
        });
    }
    let scene = root.push(json::Scene {
        extensions: None,
        // The full table (ids, names, colours, kinds, supervision) so a reader can restore it,
        // including classes that have no faces and hence no node.
        extras: raw(json!({ "printmesh_classes": mesh.classes }))?,
        name: Some("printmesh".into()),
        nodes,
    });
    root.scene = Some(scene);
    Ok((root, bin))
}

/// Appends bytes written by `fill` to `bin` and records them as one buffer view of buffer 0.
fn push_view(
    root: &mut json::Root,
    bin: &mut Vec<u8>,
    name: &str,
    target: Target,
    fill: impl FnOnce(&mut Vec<u8>),
) -> Index<View> {
    let offset = bin.len();
    fill(bin);
    root.push(View {
        buffer: Index::new(0),
        byte_length: USize64::from(bin.len() - offset),
        byte_offset: Some(USize64::from(offset)),
        byte_stride: None,
        name: Some(name.into()),
        target: Some(Valid(target)),
        extensions: None,
        extras: None,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::ClassTable;
    use crate::mesh::test_meshes::two_tets;

    fn exported(mesh: &LabeledMesh) -> (gltf::Gltf, Vec<u8>) {
        let bytes = write(mesh).unwrap();
        let gltf = gltf::Gltf::from_slice(&bytes).expect("the gltf crate accepts the file");
        (gltf, bytes)
    }

    #[test]
    fn one_node_per_class_sharing_one_position_accessor() {
        let m = two_tets();
        let (gltf, bytes) = exported(&m);
        assert_eq!(&bytes[..4], b"glTF");
        assert_eq!(
            u32::from_le_bytes(bytes[8..12].try_into().unwrap()) as usize,
            bytes.len()
        );
        assert_eq!(bytes.len() % 4, 0);
        assert_eq!(gltf.buffers().count(), 1);
        assert_eq!(gltf.accessors().count(), 1 + 3);
        let names: Vec<_> = gltf
            .nodes()
            .map(|n| n.name().unwrap().to_string())
            .collect();
        assert_eq!(names, ["A", "B", "A_B"]);
        let blob = gltf.blob.as_deref().unwrap();
        for (id, node) in gltf.nodes().enumerate() {
            let mesh = node.mesh().unwrap();
            assert_eq!(mesh.name(), node.name());
            let prim = mesh.primitives().next().unwrap();
            let pos = prim.get(&gltf::Semantic::Positions).unwrap();
            assert_eq!(pos.index(), 0);
            assert_eq!(pos.count(), m.num_vertices());
            let idx = prim.indices().unwrap();
            let view = idx.view().unwrap();
            assert_eq!(
                view.target(),
                Some(gltf::buffer::Target::ElementArrayBuffer)
            );
            assert_eq!(view.offset() % 4, 0);
            let data = &blob[view.offset()..view.offset() + view.length()];
            let got: Vec<u32> = data
                .chunks_exact(4)
                .map(|c| u32::from_le_bytes(c.try_into().unwrap()))
                .collect();
            let want: Vec<u32> = m
                .faces_of_class(id as u32)
                .iter()
                .flat_map(|&f| m.triangles[f as usize])
                .collect();
            assert_eq!(got, want);
            let material = prim.material();
            assert_eq!(material.double_sided(), id == 2);
            let [r, g, b] = m.classes.classes[id].colour;
            assert_eq!(
                material.pbr_metallic_roughness().base_color_factor(),
                [r, g, b, 1.0]
            );
        }
        let pos = gltf.accessors().next().unwrap();
        assert_eq!(pos.min().unwrap(), json!([0.0, 0.0, -1.0]));
        assert_eq!(pos.max().unwrap(), json!([1.0, 1.0, 1.0]));
        assert_eq!(
            pos.view().unwrap().target(),
            Some(gltf::buffer::Target::ArrayBuffer)
        );
    }

    #[test]
    fn extras_carry_class_ids_kinds_and_the_class_table() {
        let m = two_tets();
        let (gltf, _) = exported(&m);
        let wall = gltf.nodes().nth(2).unwrap();
        let extras: serde_json::Value =
            serde_json::from_str(wall.extras().as_ref().unwrap().get()).unwrap();
        assert_eq!(
            extras,
            json!({"class_id": 2, "name": "A_B", "kind": "wall", "parts": ["A", "B"], "supervised": true})
        );
        let part = gltf.nodes().next().unwrap();
        let extras: serde_json::Value =
            serde_json::from_str(part.extras().as_ref().unwrap().get()).unwrap();
        assert_eq!(extras["kind"], "part");
        assert!(extras.get("parts").is_none());
        let scene = gltf.default_scene().unwrap();
        assert_eq!(scene.nodes().count(), 3);
        let extras: serde_json::Value =
            serde_json::from_str(scene.extras().as_ref().unwrap().get()).unwrap();
        let table: ClassTable =
            serde_json::from_value(extras["printmesh_classes"].clone()).unwrap();
        assert_eq!(table, m.classes);
        assert_eq!(
            gltf.document.as_json().asset.generator.as_deref(),
            Some(concat!("printmesh ", env!("CARGO_PKG_VERSION")))
        );
    }

    #[test]
    fn classes_without_faces_get_no_node() {
        let mut m = two_tets();
        m.face_class[0] = 0; // the wall's only face becomes part A's
        let (gltf, _) = exported(&m);
        assert_eq!(gltf.nodes().count(), 2);
        assert_eq!(gltf.meshes().count(), 2);
        assert_eq!(gltf.materials().count(), 2);
    }
}
