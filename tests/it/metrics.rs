//! The evaluation metrics on inputs whose answers are known independently: a ground-truth
//! surface against itself, and two overlapping spheres whose lens volume has a closed form.

use glam::{DMat4, DVec3, Vec3};
use printmesh::mesh::{ClassInfo, ClassKind, ClassTable, LabeledMesh};
use printmesh::metrics::evaluate::proximity_wall;
use printmesh::metrics::{EvalCase, evaluate_mesh};
use printmesh::phantom::{OrganPhantom, PhantomOptions, generate};
use printmesh::surface::{LabelSpec, extract};
use printmesh::template::Organ;
use printmesh::volume::LabelVolume;
use printmesh::volume::preprocess::{GridMapping, VoxelBox};

/// A UV sphere (outward-wound) appended to `positions`/`triangles` with class `class`.
fn sphere(
    centre: Vec3,
    r: f32,
    class: u32,
    positions: &mut Vec<Vec3>,
    triangles: &mut Vec<[u32; 3]>,
    face_class: &mut Vec<u32>,
) {
    let (rings, segs) = (48u32, 96u32);
    let base = positions.len() as u32;
    positions.push(centre + Vec3::new(0.0, 0.0, r));
    for i in 1..rings {
        let th = std::f32::consts::PI * i as f32 / rings as f32;
        for j in 0..segs {
            let ph = 2.0 * std::f32::consts::PI * j as f32 / segs as f32;
            positions
                .push(centre + r * Vec3::new(th.sin() * ph.cos(), th.sin() * ph.sin(), th.cos()));
        }
    }
    positions.push(centre - Vec3::new(0.0, 0.0, r));
    let south = positions.len() as u32 - 1;
    let at = |i: u32, j: u32| base + 1 + (i - 1) * segs + j % segs;
    for j in 0..segs {
        triangles.push([base, at(1, j), at(1, j + 1)]);
        triangles.push([south, at(rings - 1, j + 1), at(rings - 1, j)]);
    }
    for i in 1..rings - 1 {
        for j in 0..segs {
            triangles.push([at(i, j), at(i + 1, j), at(i + 1, j + 1)]);
            triangles.push([at(i, j), at(i + 1, j + 1), at(i, j + 1)]);
        }
    }
    face_class.resize(triangles.len(), class);
}

fn part(name: &str) -> ClassInfo {
    ClassInfo {
        name: name.into(),
        colour: [0.5, 0.5, 0.5],
        kind: ClassKind::Part,
        supervised: true,
    }
}

#[test]
fn overlapping_spheres_give_the_lens_volume() {
    let _rng = crate::common::burn_rng_shared();
    // Two radius-10 spheres 12 apart: lens volume π (4r + d)(2r − d)² / 12.
    let (r, d) = (10.0f32, 12.0f32);
    let (mut p, mut t, mut c) = (Vec::new(), Vec::new(), Vec::new());
    sphere(Vec3::ZERO, r, 0, &mut p, &mut t, &mut c);
    sphere(Vec3::new(d, 0.0, 0.0), r, 1, &mut p, &mut t, &mut c);
    let classes = ClassTable {
        classes: vec![part("A"), part("B")],
    };
    let mesh = LabeledMesh::new(p, t, c, classes).unwrap();
    // Truth: label volume of the same spheres (only its grid and part count matter here).
    let n = 96usize;
    let spacing = 0.4;
    let affine = DMat4::from_translation(DVec3::new(-13.0, -19.0, -19.0))
        * DMat4::from_scale(DVec3::splat(spacing));
    let mut labels = vec![0u16; n * n * n];
    for k in 0..n {
        for j in 0..n {
            for i in 0..n {
                let w = affine.transform_point3(DVec3::new(i as f64, j as f64, k as f64));
                labels[i + n * (j + n * k)] = if w.length() < r as f64 {
                    1
                } else if (w - DVec3::new(d as f64, 0.0, 0.0)).length() < r as f64 {
                    2
                } else {
                    0
                };
            }
        }
    }
    let labels = LabelVolume::new([n; 3], labels, affine).unwrap();
    let spec = LabelSpec::from_named(&[(1, "A"), (2, "B")]);
    let truth = extract(&labels, &spec).unwrap();
    let case = EvalCase {
        labels: &labels,
        surface: &truth,
        normalise: DMat4::IDENTITY,
        wall_tolerance: 1.0,
    };
    let m = evaluate_mesh(&mesh, &case, 2000, 1).unwrap();
    let (r, d) = (r as f64, d as f64);
    let lens = std::f64::consts::PI * (4.0 * r + d) * (2.0 * r - d).powi(2) / 12.0;
    let ball = 4.0 / 3.0 * std::f64::consts::PI * r.powi(3);
    let expected = 100.0 * lens / (2.0 * ball - lens);
    println!(
        "intersection {:.3}% (closed form {expected:.3}%)",
        m.intersection_percent
    );
    assert!((m.intersection_percent - expected).abs() < 0.05 * expected);
    assert_eq!(m.watertight_parts, 2);
    assert_eq!(m.gaps, 0);
    assert_eq!(m.floaters, 0);
    // The spheres cross each other: their surfaces intersect along a circle.
    assert!(m.self_intersections > 0);
}

#[test]
fn ground_truth_against_itself_is_perfect() {
    let _rng = crate::common::burn_rng_shared();
    let organ = Organ::Heart;
    let p = generate(organ, 3, &PhantomOptions::default()).unwrap();
    let spec = LabelSpec::from_named(organ.parts());
    let truth = extract(&p.labels, &spec).unwrap();
    let normalise = GridMapping::new(&p.labels, VoxelBox::all(p.labels.dims), [2, 2, 2])
        .unwrap()
        .normalised_to_world_matrix()
        .inverse();
    let case = EvalCase {
        labels: &p.labels,
        surface: &truth,
        normalise,
        wall_tolerance: 1.0,
    };
    let m = evaluate_mesh(&truth, &case, 3000, 9).unwrap();
    for c in &m.classes {
        let a = c.agreement.expect("every class present");
        println!(
            "{}: CD×1e-3 {:.4} NC {:.4}",
            c.name,
            a.chamfer * 1e3,
            a.normal_consistency
        );
        // Two independent samplings of one surface: only the sampling distance remains
        // (3000 points: spacing ≈ 0.02 normalised units, squared ≈ 1e-4 per direction).
        assert!(a.chamfer * 1e3 < 0.5, "{}: {a:?}", c.name);
        assert!(a.normal_consistency > 0.9, "{}: {a:?}", c.name);
    }
    for (k, d) in m.dice.iter().enumerate() {
        println!("part {k}: Dice {d:?}");
        assert!(d.unwrap() > 0.9);
    }
    println!("gaps {} ({:.4}%)", m.gaps, m.gap_percent);
    assert_eq!(m.self_intersections, 0);
    assert_eq!(m.watertight_parts, 4);
    assert!(m.intersection_percent < 0.5, "{}", m.intersection_percent);
    // A mesh translated by 5 mm along x is farther: the Chamfer grows.
    let mut moved = truth.clone();
    moved.map_positions(|v| v + Vec3::new(5.0, 0.0, 0.0));
    let far = evaluate_mesh(&moved, &case, 3000, 9).unwrap();
    for (a, b) in m.classes.iter().zip(&far.classes) {
        assert!(
            b.agreement.unwrap().chamfer > 2.0 * a.agreement.unwrap().chamfer,
            "{}",
            a.name
        );
    }
}

#[test]
fn proximity_finds_the_wall_between_separately_meshed_parts() {
    let _rng = crate::common::burn_rng_shared();
    // Two radius-10 spheres 0.5 apart: faces within 2 of the other sphere lie around the
    // contact point, on both spheres; the same spheres 10 apart have no wall.
    let classes = ClassTable {
        classes: vec![part("A"), part("B")],
    };
    for (gap, expect_wall) in [(0.5f32, true), (10.0, false)] {
        let (mut p, mut t, mut c) = (Vec::new(), Vec::new(), Vec::new());
        sphere(Vec3::ZERO, 10.0, 0, &mut p, &mut t, &mut c);
        sphere(
            Vec3::new(20.0 + gap, 0.0, 0.0),
            10.0,
            1,
            &mut p,
            &mut t,
            &mut c,
        );
        let mesh = LabeledMesh::new(p, t, c, classes.clone()).unwrap();
        let wall = proximity_wall(&mesh, 0, 1, 2.0);
        assert_eq!(
            !wall.is_empty(),
            expect_wall,
            "gap {gap}: {} faces",
            wall.len()
        );
        for &f in &wall {
            let centre = mesh.corners(f as usize).iter().sum::<Vec3>() / 3.0;
            // Only faces near the contact point (10 + gap/2, 0, 0) qualify.
            assert!(
                (centre - Vec3::new(10.0 + gap / 2.0, 0.0, 0.0)).length() < 7.0,
                "{centre}"
            );
        }
        if expect_wall {
            let sides: Vec<u32> = wall.iter().map(|&f| mesh.face_class[f as usize]).collect();
            assert!(sides.contains(&0) && sides.contains(&1));
        }
    }
}
