#![no_main]
//! Template spec → template build, as `printmesh template --spec`, training configs and
//! weights files' templates reach it: on any input it must return an error, never panic, and
//! what it builds must be a valid mesh with the spec's classes, whose quality report and GLB
//! export (what the CLI does next) do not panic either.
//!
//! An input that starts with `{` is the spec's JSON (the seeds: the presets and hostile
//! cases); any other input is decoded into a spec of glued, placed and split cells (4 bytes a
//! cell), whose walls are then declared as the build reports them missing, so that random
//! arrangements get past the wall checks into assembly, subdivision and spherification.
//!
//! The template, mesh and surface sources (and the limits and atomic file writes they use) are
//! compiled here directly, without burn; `volume` (the data-based template's types) comes from
//! this crate's library.

use libfuzzer_sys::fuzz_target;

#[allow(dead_code, unused_imports)]
#[path = "../../../src/fsutil.rs"]
mod fsutil;
#[allow(dead_code, unused_imports)]
#[path = "../../../src/limits.rs"]
mod limits;
#[allow(dead_code, unused_imports)]
#[path = "../../../src/mesh/mod.rs"]
mod mesh;
#[allow(dead_code, unused_imports)]
#[path = "../../../src/surface/mod.rs"]
mod surface;
#[allow(dead_code, unused_imports)]
#[path = "../../../src/template/mod.rs"]
mod template;
// At the crate root, so `crate::volume` in the sources above resolves as in printmesh.
use printmesh_fuzz::volume;

use template::spec::{CellSpec, Glue, PartSpec, Split, WallSpec};
use template::{Template, TemplateError, TemplateSpec};

fuzz_target!(|data: &[u8]| {
    let level = u32::from(data.last().is_some_and(|b| b & 1 == 1));
    if data.first() == Some(&b'{') {
        let Ok(text) = std::str::from_utf8(data) else {
            return;
        };
        if let Ok(spec) = TemplateSpec::from_json(text) {
            check(spec, level);
        }
    } else {
        let mut spec = decode(data);
        // Declare the walls the build finds missing, drop the ones it finds absent.
        for _ in 0..64 {
            match Template::build(spec.clone(), 0) {
                Err(TemplateError::UndeclaredWall(a, b)) => spec.walls.push(wall(&a, &b)),
                Err(TemplateError::MissingWall(w)) => {
                    let table = spec.class_table().expect("it built that far");
                    let id = table.id_of(&w).expect("the wall it names");
                    let [a, b] = table.wall_parts(id).expect("a wall");
                    spec.walls
                        .retain(|s| s.parts != [a, b] && s.parts != [b, a]);
                }
                _ => break,
            }
        }
        check(spec, level);
    }
});

/// Builds `spec` and checks what the callers rely on.
fn check(spec: TemplateSpec, level: u32) {
    let valid = spec.validate().is_ok();
    let table = spec.class_table();
    assert_eq!(valid, table.is_ok(), "validate and class_table disagree");
    let Ok(t) = Template::build(spec.clone(), level) else {
        return;
    };
    assert!(valid, "an invalid spec was built");
    assert_eq!(t.mesh.classes, table.expect("checked above"));
    t.mesh.validate().expect("a built template is a valid mesh");
    assert_eq!(t.part_spheres.len(), t.mesh.classes.parts().count());
    let report = t.mesh.quality();
    if report.is_valid() {
        mesh::export::export(&t.mesh, mesh::export::MeshFormat::Glb)
            .expect("a valid template exports");
    }
    // A built spec survives its JSON (it travels in weights files). serde_json may read a
    // float back one ulp off, so the check is that it is still valid, not bit-equal.
    let json = serde_json::to_string(&spec).expect("a spec serialises");
    let back = TemplateSpec::from_json(&json).expect("and parses back");
    assert!(back.validate().is_ok(), "the spec read back is invalid");
}

const SQUARES: [[i32; 3]; 20] = [
    [1, 0, 0],
    [-1, 0, 0],
    [0, 1, 0],
    [0, -1, 0],
    [0, 0, 1],
    [0, 0, -1],
    [1, 1, 0],
    [1, -1, 0],
    [-1, 1, 0],
    [-1, -1, 0],
    [1, 0, 1],
    [1, 0, -1],
    [-1, 0, 1],
    [-1, 0, -1],
    [0, 1, 1],
    [0, 1, -1],
    [0, -1, 1],
    [0, -1, -1],
    [1, 1, 1], // not a square
    [2, 0, 0], // not a unit direction
];

const NORMALS: [[f64; 3]; 8] = [
    [1.0, 0.0, 0.0],
    [0.0, 1.0, 0.0],
    [0.0, 0.0, 1.0],
    [1.0, 1.0, 0.0],
    [1.0, -1.0, 1.0],
    [1.0, 2.0, 3.0],
    [1e-3, 1.0, 0.0],
    [0.0, 0.0, 0.0], // refused
];

fn wall(a: &str, b: &str) -> WallSpec {
    WallSpec {
        parts: [a.into(), b.into()],
        supervised: true,
        name: None,
        colour: [0.5; 3],
    }
}

/// Up to 12 cells, 4 bytes each: [placement, direction or x, split or y, normal or z].
/// Placement: 0 at a free position (bytes 1–3 as quarter units), otherwise glued to an earlier
/// cell. Byte 2's low bit splits the cell; its bits 1–2 set at 3 reuse an earlier part's name
/// or a wall's (hostile cases the validation must refuse).
fn decode(data: &[u8]) -> TemplateSpec {
    let mut spec = TemplateSpec {
        organ: "fuzz".into(),
        description: String::new(),
        parts: Vec::new(),
        cells: Vec::new(),
        walls: Vec::new(),
    };
    let part = |spec: &mut TemplateSpec, reuse: bool| -> String {
        if reuse && !spec.parts.is_empty() {
            let k = spec.parts.len() - 1;
            return if spec.parts.len() >= 2 {
                format!("p{}_p{k}", k - 1) // a wall's default name
            } else {
                spec.parts[k].name.clone()
            };
        }
        let name = format!("p{}", spec.parts.len());
        spec.parts.push(PartSpec {
            name: name.clone(),
            colour: [0.5; 3],
        });
        name
    };
    for (i, c) in data.chunks_exact(4).take(12).enumerate() {
        let (at, glued_to) = if c[0] == 0 || i == 0 {
            let q = |b: u8| f64::from(b as i8) / 4.0;
            (Some([q(c[1]), q(c[2]), q(c[3])]), None)
        } else {
            let glue = Glue {
                cell: format!("c{}", usize::from(c[0]) % i),
                direction: SQUARES[usize::from(c[1]) % SQUARES.len()],
            };
            (None, Some(glue))
        };
        let reuse = c[2] >> 1 & 3 == 3;
        let (part_name, split) = if c[2] & 1 == 1 && glued_to.is_some() {
            let split = Split {
                normal: NORMALS[usize::from(c[3]) % NORMALS.len()],
                positive: part(&mut spec, false),
                negative: part(&mut spec, reuse),
            };
            (None, Some(split))
        } else {
            (Some(part(&mut spec, reuse)), None)
        };
        spec.cells.push(CellSpec {
            name: format!("c{i}"),
            at,
            glued_to,
            part: part_name,
            split,
        });
    }
    spec
}
