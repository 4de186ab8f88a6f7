//! The properties every unified template must have, for every organ and subdivision level
//! 0..=3: closed, oriented, genus-0 parts with positive volume; walls shared by exactly their
//! two parts through the same vertex indices; no duplicated vertices; no self-intersections.

use printmesh::limits;
use printmesh::mesh::topology::Topology;
use printmesh::mesh::{ClassKind, LabeledMesh};
use printmesh::template::{Organ, Template, TemplateError, TemplateSpec};
use std::collections::BTreeSet;
use std::process::Command;

fn each_template(check: impl Fn(Organ, u32, &LabeledMesh)) {
    for organ in Organ::ALL {
        for levels in 0..=3 {
            let t = Template::preset(organ, levels)
                .unwrap_or_else(|e| panic!("{} L{levels}: {e}", organ.name()));
            check(organ, levels, &t.mesh);
        }
    }
}

#[test]
fn every_part_is_a_closed_oriented_sphere_with_positive_volume() {
    each_template(|organ, levels, mesh| {
        let report = mesh.quality();
        for p in &report.parts {
            assert!(
                p.closed_and_oriented,
                "{} L{levels} {}: not closed/oriented",
                organ.name(),
                p.name
            );
            assert!(
                p.vertex_manifold,
                "{} L{levels} {}: not manifold",
                organ.name(),
                p.name
            );
            assert_eq!(
                p.euler_characteristic,
                2,
                "{} L{levels} {}",
                organ.name(),
                p.name
            );
            assert!(
                p.volume > 0.0,
                "{} L{levels} {}: volume {}",
                organ.name(),
                p.name,
                p.volume
            );
        }
        assert_eq!(report.duplicate_vertices, 0, "{} L{levels}", organ.name());
        assert_eq!(
            report.self_intersecting_pairs,
            0,
            "{} L{levels}",
            organ.name()
        );
        assert!(
            report.is_valid(),
            "{} L{levels}: {:?}",
            organ.name(),
            report.problems()
        );
        println!(
            "{:12} L{levels}: {:6} vertices {:6} faces, edge CV {:.3}, min angle {:5.1}°",
            organ.name(),
            report.vertices,
            report.faces,
            report.edge_length_cv,
            report.min_angle_deg
        );
    });
}

/// Each wall face's edges touch only the wall itself, its two parts' outer faces, or other
/// walls of those parts; the wall's triangles appear in both parts' closed surfaces (once
/// flipped) and in no other part's.
#[test]
fn walls_are_shared_by_exactly_their_two_parts() {
    each_template(|organ, levels, mesh| {
        let topo = Topology::new(mesh.num_vertices(), &mesh.triangles);
        let kind = |c: u32| mesh.classes.classes[c as usize].kind;
        for wall in mesh.classes.walls() {
            let ClassKind::Wall { a, b } = kind(wall) else {
                unreachable!()
            };
            let faces = mesh.faces_of_class(wall);
            assert!(
                !faces.is_empty(),
                "{} L{levels}: wall {wall} empty",
                organ.name()
            );
            let allowed = |c: u32| match kind(c) {
                ClassKind::Part => c == a || c == b,
                ClassKind::Wall { a: p, b: q } => [p, q].iter().any(|x| *x == a || *x == b),
            };
            for &f in &faces {
                for &e in &topo.face_edges[f as usize] {
                    for &g in topo.edge_faces.row(e as usize) {
                        assert!(
                            allowed(mesh.face_class[g as usize]),
                            "{} L{levels}: wall {wall} touches class {}",
                            organ.name(),
                            mesh.face_class[g as usize]
                        );
                    }
                }
            }
            for part in mesh.classes.parts() {
                let surface: BTreeSet<[u32; 3]> =
                    mesh.closed_surface_triangles(part).into_iter().collect();
                for &f in &faces {
                    let t = mesh.triangles[f as usize];
                    let expected = if part == a {
                        Some(t)
                    } else if part == b {
                        Some([t[0], t[2], t[1]])
                    } else {
                        None
                    };
                    match expected {
                        Some(t) => assert!(surface.contains(&t)),
                        None => {
                            assert!(!surface.contains(&t) && !surface.contains(&[t[0], t[2], t[1]]))
                        }
                    }
                }
            }
        }
    });
}

#[test]
fn organ_specific_structure() {
    each_template(|organ, levels, mesh| {
        let classes = &mesh.classes;
        let topo = Topology::new(mesh.num_vertices(), &mesh.triangles);
        let components = topo.face_components().1;
        match organ {
            Organ::Heart => {
                assert_eq!(classes.parts().count(), 4);
                let unsupervised: Vec<&str> = classes
                    .classes
                    .iter()
                    .filter(|c| !c.supervised)
                    .map(|c| c.name.as_str())
                    .collect();
                assert_eq!(unsupervised, ["LA_RA"]);
                assert_eq!(components, 1);
            }
            Organ::Hippocampus => {
                assert_eq!(classes.walls().count(), 1);
                assert_eq!(components, 1);
            }
            Organ::Lungs => {
                assert_eq!(
                    components, 2,
                    "L{levels}: left and right lungs are separate"
                );
                // LR, MR, UR pairwise adjacent, their three walls meeting along a line: edges
                // whose faces belong to all three walls.
                let walls: Vec<u32> = ["LR_MR", "LR_UR", "MR_UR"]
                    .map(|n| classes.id_of(n).unwrap())
                    .to_vec();
                let triple_edges = (0..topo.edges.len())
                    .filter(|&e| {
                        let on: BTreeSet<u32> = topo
                            .edge_faces
                            .row(e)
                            .iter()
                            .map(|&f| mesh.face_class[f as usize])
                            .collect();
                        walls.iter().all(|w| on.contains(w))
                    })
                    .count();
                assert!(
                    triple_edges >= 1 << levels,
                    "L{levels}: {triple_edges} triple-line edges"
                );
                assert!(classes.id_of("LL_UL").is_some());
            }
        }
    });
}

/// "Every part initially a sphere while walls stay flat": a vertex on the outer faces of part
/// p lies on p's sphere; all vertices of a wall lie in one plane.
#[test]
fn parts_are_spherical_and_walls_are_flat() {
    for organ in Organ::ALL {
        for levels in 0..=3 {
            let t = Template::preset(organ, levels).unwrap();
            let mesh = &t.mesh;
            for (f, tri) in mesh.triangles.iter().enumerate() {
                let class = mesh.face_class[f];
                if mesh.classes.classes[class as usize].kind != ClassKind::Part {
                    continue;
                }
                let s = t.part_spheres[class as usize];
                for &v in tri {
                    let r = mesh.positions[v as usize].as_dvec3().distance(s.centre);
                    assert!(
                        (r - s.radius).abs() < 1e-5 * s.radius,
                        "{} L{levels}: vertex {v} at {r}, sphere {}",
                        organ.name(),
                        s.radius
                    );
                }
            }
            for wall in mesh.classes.walls() {
                let faces = mesh.faces_of_class(wall);
                let normals = mesh.face_normals();
                let areas = mesh.face_areas();
                let n = faces
                    .iter()
                    .map(|&f| normals[f as usize] * areas[f as usize])
                    .sum::<glam::Vec3>()
                    .normalize();
                let verts: BTreeSet<u32> = faces
                    .iter()
                    .flat_map(|&f| mesh.triangles[f as usize])
                    .collect();
                let centroid = verts
                    .iter()
                    .map(|&v| mesh.positions[v as usize])
                    .sum::<glam::Vec3>()
                    / verts.len() as f32;
                let worst = verts
                    .iter()
                    .map(|&v| (mesh.positions[v as usize] - centroid).dot(n).abs())
                    .fold(0.0, f32::max);
                assert!(
                    worst < 1e-5,
                    "{} L{levels} wall {wall}: {worst} off its plane",
                    organ.name()
                );
            }
        }
    }
}

/// The presets sit in RAS+ like the scans they will be aligned to: +x patient right,
/// +y anterior, +z superior (a mirrored template could only be aligned by a reflection).
#[test]
fn presets_are_placed_anatomically_in_ras() {
    let centre = |organ: Organ, part: &str| {
        let t = Template::preset(organ, 0).unwrap();
        t.part_spheres[t.mesh.classes.id_of(part).unwrap() as usize].centre
    };
    let heart = |p| centre(Organ::Heart, p);
    assert!(heart("RV").x > heart("LV").x && heart("RA").x > heart("LA").x);
    assert!(heart("LA").z > heart("LV").z && heart("RA").z > heart("RV").z);
    let lungs = |p| centre(Organ::Lungs, p);
    assert!(lungs("LR").x > 0.0 && lungs("LL").x < 0.0);
    assert!(lungs("UR").z > lungs("LR").z && lungs("UL").z > lungs("LL").z);
    assert!(lungs("MR").y > lungs("UR").y, "the middle lobe is anterior");
    let hippo = |p| centre(Organ::Hippocampus, p);
    assert!(hippo("anterior").y > hippo("posterior").y);
}

/// A cell whose "part" names a wall (the class lookup gives a wall id, which once indexed past
/// the parts and panicked) is refused with the field and value, from the JSON a user writes
/// and from a weights file's template alike.
#[test]
fn a_spec_naming_a_wall_as_a_part_is_refused_not_a_panic() {
    let text = Organ::Heart
        .spec_json()
        .replacen("\"part\": \"LV\"", "\"part\": \"LV_RV\"", 1);
    let spec = TemplateSpec::from_json(&text).unwrap();
    let err = Template::build(spec.clone(), 2).unwrap_err();
    assert_eq!(
        err.to_string(),
        "template spec: cells[0].part: \"LV_RV\" is a wall, not a part: a cell is one of the \
         \"parts\""
    );
    assert_eq!(Template::from_meta(spec.clone(), 1, None).unwrap_err(), err);
    assert_eq!(spec.class_table().unwrap_err(), err);
}

/// 300,000 parts: refused by the parts limit (checked before any per-part work), not after
/// minutes of quadratic validation.
#[test]
fn a_spec_with_300k_parts_is_refused_by_the_parts_limit() {
    let parts: Vec<String> = (0..300_000)
        .map(|i| format!("{{\"name\": \"p{i}\", \"colour\": [0.5, 0.5, 0.5]}}"))
        .collect();
    let text = format!(
        "{{\"organ\": \"many\", \"parts\": [{}], \"cells\": [], \"walls\": []}}",
        parts.join(",")
    );
    let err = TemplateSpec::from_json(&text)
        .and_then(|spec| Template::build(spec, 0))
        .unwrap_err();
    assert!(
        matches!(&err, TemplateError::Limit(e) if e.limit == limits::MAX_PARTS && e.value == 300_000),
        "{err}"
    );
    assert!(
        err.to_string().contains(
            "parts in the template spec is 300000, the limit is 255 (printmesh::limits::MAX_PARTS)"
        ),
        "{err}"
    );
}

/// `template --spec` reads at most MAX_SPEC_FILE_BYTES: a (sparse) 10 GB file is refused from
/// its size, without being read.
#[test]
fn an_oversize_spec_file_is_refused_without_reading_it() {
    let dir = tempfile::tempdir().unwrap();
    let spec = dir.path().join("huge.json");
    std::fs::File::create(&spec)
        .unwrap()
        .set_len(10 << 30)
        .unwrap();
    let glb = dir.path().join("t.glb");
    let run = Command::new(env!("CARGO_BIN_EXE_printmesh"))
        .args(["template", "--spec"])
        .arg(&spec)
        .arg("-o")
        .arg(&glb)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(!run.status.success());
    assert!(
        stderr.contains(
            "huge.json in bytes is 10737418240, the limit is 4194304 \
             (printmesh::limits::MAX_SPEC_FILE_BYTES)"
        ),
        "{stderr}"
    );
    assert!(!glb.exists());
}
