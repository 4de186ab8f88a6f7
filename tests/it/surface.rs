//! Multi-label surface extraction, voxelisation, components and decimation on label volumes
//! whose answers are known independently (analytic volumes, voxel counts, corner positions).

use glam::{DMat3, DMat4, DVec3};
use printmesh::limits;
use printmesh::mesh::ClassKind;
use printmesh::mesh::quality::QualityReport;
use printmesh::surface::{
    Connectivity, DecimateOptions, ExtractOptions, LabelSpec, SmoothOptions, SurfaceError,
    data_template, decimate, dice, extract, extract_with, gaps, label_components, voxelise,
    voxelise_part,
};
use printmesh::volume::LabelVolume;
use rand::{Rng, SeedableRng};
use std::f64::consts::PI;
use std::process::Command;

fn volume(dims: [usize; 3], affine: DMat4, f: impl Fn(DVec3) -> u16) -> LabelVolume {
    let mut data = Vec::with_capacity(dims[0] * dims[1] * dims[2]);
    for k in 0..dims[2] {
        for j in 0..dims[1] {
            for i in 0..dims[0] {
                data.push(f(DVec3::new(i as f64, j as f64, k as f64)));
            }
        }
    }
    LabelVolume::new(dims, data, affine).unwrap()
}

fn mask(v: &LabelVolume, label: u16) -> Vec<bool> {
    v.data.iter().map(|&x| x == label).collect()
}

fn count(v: &LabelVolume, label: u16) -> usize {
    v.data.iter().filter(|&&x| x == label).count()
}

fn part<'a>(q: &'a QualityReport, name: &str) -> &'a printmesh::mesh::quality::PartCheck {
    q.parts
        .iter()
        .find(|p| p.name == name)
        .unwrap_or_else(|| panic!("no part {name}"))
}

fn unsmoothed() -> ExtractOptions {
    ExtractOptions {
        smoothing: SmoothOptions {
            iterations: 0,
            ..Default::default()
        },
    }
}

fn in_box(p: DVec3, lo: [f64; 3], hi: [f64; 3]) -> bool {
    (0..3).all(|a| p[a] >= lo[a] && p[a] < hi[a])
}

#[test]
fn ball_is_a_closed_sphere_with_the_right_volume_and_dice() {
    let (dims, r, c) = ([32, 32, 32], 10.0, DVec3::splat(15.5));
    let labels = volume(dims, DMat4::IDENTITY, |p| (p.distance(c) <= r) as u16);
    let spec = LabelSpec::from_labels([1]);
    let e = extract_with(&labels, &spec, &ExtractOptions::default()).unwrap();
    let q = e.mesh.quality();
    assert!(q.is_valid(), "{:?}", q.problems());
    let p = &q.parts[0];
    assert_eq!(p.euler_characteristic, 2);
    let exact = 4.0 / 3.0 * PI * r * r * r;
    let voxels = count(&labels, 1) as f64;
    let rel = (p.volume - exact) / exact;
    let filled = voxelise_part(&e.mesh, 0, dims, labels.affine).unwrap();
    let d = dice(&filled, &mask(&labels, 1));
    println!(
        "ball r={r}: {} vertices, {} faces, volume {:.1} (exact {exact:.1}, {:+.2}%; {voxels} voxels), Dice {d:.4}, split cells {}, strata {:?}",
        q.vertices,
        q.faces,
        p.volume,
        100.0 * rel,
        e.stats.split_cells,
        e.stats.smoothing
    );
    assert!(rel.abs() < 0.03, "{rel}");
    assert!(d >= 0.97, "{d}");
    assert_eq!(e.stats.non_manifold_vertices, 0);
    // Unsmoothed, the surface is the voxel boundary: its volume is the voxel count.
    let raw = extract_with(&labels, &spec, &unsmoothed())
        .unwrap()
        .mesh
        .quality();
    assert!((raw.parts[0].volume - voxels).abs() < 1e-6 * voxels);
    assert!(raw.is_valid(), "{:?}", raw.problems());
}

#[test]
fn two_touching_boxes_share_one_wall() {
    let labels = volume([16, 10, 10], DMat4::IDENTITY, |p| {
        if !in_box(p, [2.0, 2.0, 2.0], [14.0, 8.0, 8.0]) {
            0
        } else if p.x < 8.0 {
            1
        } else {
            2
        }
    });
    let spec = LabelSpec::from_json(r#"{"parts": [{"label": 1, "name": "A", "colour": [1, 0, 0]}, {"label": 2, "name": "B", "colour": [0, 0, 1]}]}"#).unwrap();
    let mesh = extract(&labels, &spec).unwrap();
    let names: Vec<&str> = mesh
        .classes
        .classes
        .iter()
        .map(|c| c.name.as_str())
        .collect();
    assert_eq!(names, ["A", "B", "A_B"]);
    assert_eq!(mesh.classes.classes[2].kind, ClassKind::Wall { a: 0, b: 1 });
    assert!(mesh.classes.classes[2].supervised);
    assert_eq!(mesh.classes.classes[2].colour, [0.5, 0.0, 0.5]);
    let q = mesh.quality();
    assert!(q.is_valid(), "{:?}", q.problems());
    assert_eq!(q.duplicate_vertices, 0);
    assert_eq!(q.self_intersecting_pairs, 0);
    assert!(q.walls[0].shared && q.walls[0].faces > 0);
    // The wall's faces are in both closed surfaces, by index, once oriented each way.
    let wall = mesh.faces_of_class(2);
    let (sa, sb) = (
        mesh.closed_surface_triangles(0),
        mesh.closed_surface_triangles(1),
    );
    for &f in &wall {
        let t = mesh.triangles[f as usize];
        assert!(sa.contains(&t) && sb.contains(&[t[0], t[2], t[1]]));
    }
    // The wall points out of A (+x) and lies in the plane x = 7.5.
    for &f in &wall {
        let [a, b, c] = mesh.corners(f as usize);
        assert!((b - a).cross(c - a).x > 0.0);
        assert!([a, b, c].iter().all(|p| (p.x - 7.5).abs() < 1e-5));
    }
    for (name, exact) in [("A", 216.0), ("B", 216.0)] {
        let p = part(&q, name);
        assert_eq!(p.euler_characteristic, 2);
        println!("box {name}: volume {:.1} (voxels {exact})", p.volume);
        assert!((p.volume - exact).abs() < 0.05 * exact, "{}", p.volume);
    }
}

#[test]
fn three_wedges_of_a_cylinder_meet_on_a_junction_line() {
    let labels = volume([24, 24, 22], DMat4::IDENTITY, |p| {
        let (x, y) = (p.x - 11.5, p.y - 11.5);
        if x * x + y * y > 81.0 || p.z < 3.0 || p.z > 18.0 {
            return 0;
        }
        let angle = y.atan2(x).rem_euclid(2.0 * PI);
        1 + (angle / (2.0 * PI / 3.0)).floor().min(2.0) as u16
    });
    let spec = LabelSpec::from_labels([1, 2, 3]);
    let e = extract_with(&labels, &spec, &ExtractOptions::default()).unwrap();
    let q = e.mesh.quality();
    assert!(q.is_valid(), "{:?}", q.problems());
    assert_eq!(q.walls.len(), 3);
    let total: f64 = q.parts.iter().map(|p| p.volume).sum();
    let voxels = (count(&labels, 1) + count(&labels, 2) + count(&labels, 3)) as f64;
    println!(
        "wedges: volumes {:?}, sum {total:.1} vs {voxels} voxels, strata {:?}",
        q.parts.iter().map(|p| p.volume).collect::<Vec<_>>(),
        e.stats.smoothing
    );
    assert!(e.stats.smoothing.junction > 0 && e.stats.smoothing.fixed > 0);
    for p in &q.parts {
        assert_eq!(p.euler_characteristic, 2);
    }
    assert!((total - voxels).abs() < 0.06 * voxels);
    // Voxelising every part gives each label back, and no voxel twice.
    let back = voxelise(&e.mesh, labels.dims, labels.affine, Some(&spec)).unwrap();
    for l in 1..=3 {
        let d = dice(&mask(&back, l), &mask(&labels, l));
        println!("wedge {l}: Dice {d:.4}");
        assert!(d > 0.93, "{l}: {d}");
    }
}

#[test]
fn l_shape_of_boxes_touching_along_an_edge() {
    // A at the corner, B along +x, C along +y: B and C meet only along a line (no wall).
    let labels = volume([16, 16, 10], DMat4::IDENTITY, |p| {
        if p.z < 2.0 || p.z >= 8.0 {
            0
        } else if in_box(p, [2.0, 2.0, 0.0], [8.0, 8.0, 10.0]) {
            1
        } else if in_box(p, [8.0, 2.0, 0.0], [14.0, 8.0, 10.0]) {
            2
        } else if in_box(p, [2.0, 8.0, 0.0], [8.0, 14.0, 10.0]) {
            3
        } else {
            0
        }
    });
    let mesh = extract(&labels, &LabelSpec::from_labels([1, 2, 3])).unwrap();
    let walls: Vec<&str> = mesh
        .classes
        .walls()
        .map(|w| mesh.classes.classes[w as usize].name.as_str())
        .collect();
    assert_eq!(walls, ["label_1_label_2", "label_1_label_3"]);
    let q = mesh.quality();
    assert!(q.is_valid(), "{:?}", q.problems());
}

#[test]
fn nested_spheres_inner_part_is_all_wall() {
    let c = DVec3::splat(13.5);
    let labels = volume([28, 28, 28], DMat4::IDENTITY, |p| {
        let d = p.distance(c);
        if d <= 5.0 {
            2
        } else if d <= 11.0 {
            1
        } else {
            0
        }
    });
    let spec = LabelSpec::from_json(
        r#"{"parts": [{"label": 1, "name": "outer"}, {"label": 2, "name": "inner"}]}"#,
    )
    .unwrap();
    let mesh = extract(&labels, &spec).unwrap();
    let q = mesh.quality();
    let (outer, inner) = (part(&q, "outer"), part(&q, "inner"));
    assert!(inner.is_valid_sphere(), "{inner:?}");
    // The shell's closed surface is two spheres: outer faces + the wall, reversed.
    assert!(outer.closed_and_oriented && outer.vertex_manifold);
    assert_eq!(outer.euler_characteristic, 4);
    assert_eq!(
        q.faces_per_class[1], 0,
        "the inner part has no faces of its own"
    );
    assert_eq!(q.walls.len(), 1);
    assert_eq!(q.walls[0].faces, inner.faces);
    assert_eq!(q.duplicate_vertices, 0);
    assert_eq!(q.self_intersecting_pairs, 0);
    let (vi, vo) = (4.0 / 3.0 * PI * 125.0, 4.0 / 3.0 * PI * (1331.0 - 125.0));
    let (ni, no) = (count(&labels, 2) as f64, count(&labels, 1) as f64);
    println!(
        "nested: inner {:.1} (exact {vi:.1}, {ni} voxels), shell {:.1} (exact {vo:.1}, {no} voxels)",
        inner.volume, outer.volume
    );
    assert!((inner.volume - ni).abs() < 0.03 * ni);
    assert!((inner.volume - vi).abs() < 0.1 * vi);
    assert!((outer.volume - vo).abs() < 0.03 * vo);
}

/// Voxel axes scaled (0.7, 1.3, 2.1) mm, rotated obliquely, the first one mirrored.
fn oblique_mirroring_affine() -> DMat4 {
    let rotation = DMat3::from_axis_angle(DVec3::new(1.0, 2.0, 0.5).normalize(), 0.6);
    let linear = rotation * DMat3::from_diagonal(DVec3::new(-0.7, 1.3, 2.1));
    let mut a = DMat4::from_mat3(linear);
    a.w_axis = glam::DVec4::new(-40.0, 12.5, 80.0, 1.0);
    a
}

#[test]
fn oblique_mirroring_anisotropic_affine_gives_world_coordinates_and_outward_faces() {
    let affine = oblique_mirroring_affine();
    assert!(DMat3::from_mat4(affine).determinant() < 0.0);
    let (lo, hi) = ([3.0, 2.0, 4.0], [9.0, 6.0, 7.0]);
    let labels = volume([12, 10, 10], affine, |p| in_box(p, lo, hi) as u16);
    assert!(labels.is_mirroring());
    let spec = LabelSpec::from_labels([1]);
    let voxel_volume = DMat3::from_mat4(affine).determinant().abs();
    let voxels = count(&labels, 1) as f64;
    assert_eq!(voxels, 72.0);
    // Unsmoothed: the vertices are voxel corners, the world bbox is that of the box corners.
    let raw = extract_with(&labels, &spec, &unsmoothed()).unwrap().mesh;
    let corner = |c: usize| {
        DVec3::new(
            if c & 1 == 0 { lo[0] } else { hi[0] } - 0.5,
            if c & 2 == 0 { lo[1] } else { hi[1] } - 0.5,
            if c & 4 == 0 { lo[2] } else { hi[2] } - 0.5,
        )
    };
    let world: Vec<DVec3> = (0..8).map(|c| affine.transform_point3(corner(c))).collect();
    let expect_lo = world.iter().fold(DVec3::INFINITY, |m, p| m.min(*p));
    let expect_hi = world.iter().fold(DVec3::NEG_INFINITY, |m, p| m.max(*p));
    let got_lo = raw
        .positions
        .iter()
        .fold(DVec3::INFINITY, |m, p| m.min(p.as_dvec3()));
    let got_hi = raw
        .positions
        .iter()
        .fold(DVec3::NEG_INFINITY, |m, p| m.max(p.as_dvec3()));
    assert!(
        (got_lo - expect_lo).abs().max_element() < 1e-4,
        "{got_lo} {expect_lo}"
    );
    assert!(
        (got_hi - expect_hi).abs().max_element() < 1e-4,
        "{got_hi} {expect_hi}"
    );
    // Every vertex is a voxel corner of the box.
    let inverse = affine.inverse();
    for p in &raw.positions {
        let v = inverse.transform_point3(p.as_dvec3()) + 0.5;
        assert!((v - v.round()).abs().max_element() < 1e-4, "{v}");
    }
    let q = raw.quality();
    assert!(q.is_valid(), "{:?}", q.problems());
    assert!(
        (q.parts[0].volume - voxels * voxel_volume).abs() < 1e-4 * voxels * voxel_volume,
        "{}",
        q.parts[0].volume
    );
    // Voxelising on the same oblique grid gives the label back exactly.
    assert_eq!(
        dice(
            &voxelise_part(&raw, 0, labels.dims, affine).unwrap(),
            &mask(&labels, 1)
        ),
        1.0
    );
    // Smoothed: still outward, vertices inside their cells (within the box's corner hull).
    let smooth = extract(&labels, &spec).unwrap();
    let q = smooth.quality();
    assert!(q.is_valid(), "{:?}", q.problems());
    let ratio = q.parts[0].volume / (voxels * voxel_volume);
    println!("oblique smoothed: volume ratio to voxels {ratio:.3}");
    assert!(ratio > 0.8 && ratio < 1.1, "{ratio}");
    for p in &smooth.positions {
        let v = inverse.transform_point3(p.as_dvec3());
        assert!(
            (0..3).all(|a| v[a] >= lo[a] - 1.0 - 1e-4 && v[a] <= hi[a] + 1e-4),
            "{v}"
        );
    }
    // The same labels on the non-mirrored grid give the same volume, also positive.
    let plain = LabelVolume::new(
        labels.dims,
        labels.data.clone(),
        affine * DMat4::from_scale(DVec3::new(-1.0, 1.0, 1.0)),
    )
    .unwrap();
    let q2 = extract_with(&plain, &spec, &unsmoothed())
        .unwrap()
        .mesh
        .quality();
    assert!((q2.parts[0].volume - voxels * voxel_volume).abs() < 1e-3);
    println!(
        "oblique mirrored: volume {:.3} = {voxels} voxels × {voxel_volume:.3} mm³",
        q2.parts[0].volume
    );
}

#[test]
fn gaps_and_floaters_are_counted() {
    let dims = [24, 24, 24];
    let solid = |p: DVec3| in_box(p, [2.0, 2.0, 2.0], [22.0, 22.0, 22.0]);
    let labels = volume(dims, DMat4::IDENTITY, |p| solid(p) as u16);
    let bg = |v: u16| v == 0;
    assert_eq!(gaps(&labels, bg, Connectivity::Six).unwrap().count, 0);
    // Five cavities of different shapes and sizes, well apart.
    let holes: [([f64; 3], [f64; 3]); 5] = [
        ([4.0, 4.0, 4.0], [6.0, 6.0, 6.0]),
        ([10.0, 4.0, 4.0], [11.0, 5.0, 5.0]),
        ([15.0, 15.0, 15.0], [19.0, 17.0, 16.0]),
        ([4.0, 15.0, 10.0], [5.0, 19.0, 11.0]),
        ([12.0, 12.0, 4.0], [13.0, 13.0, 5.0]),
    ];
    let carved = volume(dims, DMat4::IDENTITY, |p| {
        (solid(p) && !holes.iter().any(|(lo, hi)| in_box(p, *lo, *hi))) as u16
    });
    for c in [
        Connectivity::Six,
        Connectivity::Eighteen,
        Connectivity::TwentySix,
    ] {
        let g = gaps(&carved, bg, c).unwrap();
        assert_eq!(g.count, 5, "{c:?}");
        assert_eq!(g.sizes, vec![8, 8, 4, 1, 1]);
    }
    // A carved hole open to the outside is not a gap.
    let open = volume(dims, DMat4::IDENTITY, |p| {
        (solid(p) && !in_box(p, [10.0, 10.0, 0.0], [12.0, 12.0, 6.0])) as u16
    });
    assert_eq!(gaps(&open, bg, Connectivity::Six).unwrap().count, 0);
    // Floaters: three detached blobs beside the solid.
    let blobs = volume([32, 24, 24], DMat4::IDENTITY, |p| {
        (solid(p)
            || in_box(p, [25.0, 2.0, 2.0], [27.0, 4.0, 4.0])
            || in_box(p, [25.0, 10.0, 10.0], [26.0, 11.0, 11.0])
            || in_box(p, [28.0, 20.0, 2.0], [31.0, 22.0, 3.0])) as u16
    });
    let s = label_components(&blobs, 1, Connectivity::Six).unwrap();
    assert_eq!(s.count, 4);
    assert_eq!(s.floaters, 3);
    assert_eq!(s.sizes, vec![8000, 8, 6, 1]);
    assert_eq!(s.floater_voxels, 15);
    assert_eq!(
        label_components(&labels, 1, Connectivity::TwentySix)
            .unwrap()
            .floaters,
        0
    );
}

#[test]
fn unlisted_labels_are_background_and_empty_volumes_are_errors() {
    let c = DVec3::splat(8.0);
    let labels = volume([18, 18, 18], DMat4::IDENTITY, |p| {
        if p.distance(c) <= 5.0 {
            1
        } else if p.x > 12.0 {
            9
        } else {
            0
        }
    });
    let spec = LabelSpec::from_labels([1]);
    let mesh = extract(&labels, &spec).unwrap();
    assert_eq!(mesh.classes.len(), 1);
    let q = mesh.quality();
    assert!(q.is_valid(), "{:?}", q.problems());
    // Unsmoothed, the part is exactly the label-1 voxels.
    let raw = extract_with(&labels, &spec, &unsmoothed()).unwrap().mesh;
    assert_eq!(
        dice(
            &voxelise_part(&raw, 0, labels.dims, labels.affine).unwrap(),
            &mask(&labels, 1)
        ),
        1.0
    );
    let empty = volume([8, 8, 8], DMat4::IDENTITY, |_| 0);
    assert_eq!(
        extract(&empty, &spec),
        Err(SurfaceError::NoLabels { labels: vec![1] })
    );
    let only_unlisted = volume(
        [8, 8, 8],
        DMat4::IDENTITY,
        |p| if p.x > 3.0 { 9 } else { 0 },
    );
    let err = extract(&only_unlisted, &spec).unwrap_err();
    assert!(
        err.to_string().contains("none of the spec's labels [1]"),
        "{err}"
    );
    assert!(matches!(
        extract(&empty, &LabelSpec::from_volume(&empty)),
        Err(SurfaceError::Spec(_))
    ));
    // A spec part absent from the volume keeps its class but is reported.
    let spec2 = LabelSpec::from_labels([1, 4]);
    let e = extract_with(&labels, &spec2, &ExtractOptions::default()).unwrap();
    assert_eq!(e.stats.absent_parts, ["label_4"]);
    assert_eq!(e.mesh.faces_per_class()[1], 0);
}

#[test]
fn a_label_touching_the_border_is_closed() {
    let labels = volume([6, 7, 5], DMat4::IDENTITY, |p| {
        (p.x < 3.0) as u16 + 2 * (p.x >= 3.0) as u16
    });
    let mesh = extract(&labels, &LabelSpec::from_labels([1, 2])).unwrap();
    let q = mesh.quality();
    assert!(q.is_valid(), "{:?}", q.problems());
}

/// Voxels of one label touching only along an edge (18-connected: one surface through a thin
/// tube) or only at a corner (two surfaces), and a 3D checkerboard: always closed, oriented,
/// manifold, without duplicated vertices or self-intersections.
#[test]
fn diagonal_contacts_are_manifold() {
    let spec = LabelSpec::from_labels([1]);
    let at = |cells: &'static [[f64; 3]]| {
        move |p: DVec3| cells.iter().any(|c| DVec3::from(*c) == p) as u16
    };
    let edge = volume(
        [4, 4, 3],
        DMat4::IDENTITY,
        at(&[[1.0, 1.0, 1.0], [2.0, 2.0, 1.0]]),
    );
    let corner = volume(
        [4, 4, 4],
        DMat4::IDENTITY,
        at(&[[1.0, 1.0, 1.0], [2.0, 2.0, 2.0]]),
    );
    let checker = volume([6, 6, 6], DMat4::IDENTITY, |p| {
        (in_box(p, [1.0; 3], [5.0; 3]) && (p.x + p.y + p.z) as i64 % 2 == 0) as u16
    });
    // Checkerboard: label 1 connects across every face diagonal (it outranks background), so
    // the block is one body whose 4 fully enclosed odd voxels are cavities: Euler 2 + 4·2.
    assert_eq!(
        gaps(&checker, |v| v == 0, Connectivity::Six).unwrap().count,
        4
    );
    for (name, labels, euler) in [
        ("edge", &edge, 2),
        ("corner", &corner, 4),
        ("checkerboard", &checker, 10),
    ] {
        for options in [unsmoothed(), ExtractOptions::default()] {
            let e = extract_with(labels, &spec, &options).unwrap();
            let q = e.mesh.quality();
            let p = &q.parts[0];
            println!(
                "{name}: closed {} manifold {} Euler {} volume {:.2}, split cells {}, doubled edges {}, self-intersections {}",
                p.closed_and_oriented,
                p.vertex_manifold,
                p.euler_characteristic,
                p.volume,
                e.stats.split_cells,
                e.stats.doubled_edges,
                q.self_intersecting_pairs
            );
            assert!(p.closed_and_oriented && p.vertex_manifold, "{name}");
            assert!(p.volume > 0.0, "{name}");
            assert_eq!(q.duplicate_vertices, 0, "{name}");
            assert_eq!(q.self_intersecting_pairs, 0, "{name}");
            assert_eq!(p.euler_characteristic, euler, "{name}");
        }
    }
    assert_eq!(
        extract_with(&edge, &spec, &unsmoothed())
            .unwrap()
            .stats
            .doubled_edges,
        2
    );
    assert_eq!(
        extract_with(&corner, &spec, &unsmoothed())
            .unwrap()
            .stats
            .split_cells,
        1
    );
}

/// Random label volumes (noise and blobs, up to 5 labels): every part's closed surface is
/// closed and oriented, and manifold whenever no unresolvable cell was counted; no duplicated
/// vertices; no self-intersections except in dense 4-label noise, where they are counted.
#[test]
fn random_label_volumes_give_closed_oriented_surfaces() {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    let mut with_non_manifold = 0;
    let (mut split, mut doubled, mut pinched, mut clean, mut untangled, mut left) =
        (0, 0, 0, 0, 0, 0);
    for trial in 0..60 {
        let labels_n = 2 + trial % 4;
        let dims = [6 + trial % 3, 5 + trial % 4, 6];
        let noise = trial % 2 == 0;
        let seeds: Vec<(DVec3, u16)> = (0..6)
            .map(|_| {
                let p = DVec3::new(
                    rng.random_range(0.0..dims[0] as f64),
                    rng.random_range(0.0..dims[1] as f64),
                    rng.random_range(0.0..6.0),
                );
                (p, rng.random_range(0..labels_n as u16))
            })
            .collect();
        let data: Vec<u16> = (0..dims[0] * dims[1] * dims[2])
            .map(|i| {
                if noise {
                    rng.random_range(0..labels_n as u16)
                } else {
                    let p = DVec3::new(
                        (i % dims[0]) as f64,
                        ((i / dims[0]) % dims[1]) as f64,
                        (i / (dims[0] * dims[1])) as f64,
                    );
                    seeds
                        .iter()
                        .min_by(|a, b| a.0.distance(p).total_cmp(&b.0.distance(p)))
                        .map(|s| s.1)
                        .unwrap_or(0)
                }
            })
            .collect();
        let labels = LabelVolume::new(dims, data, DMat4::IDENTITY).unwrap();
        let spec = LabelSpec::from_labels(1..labels_n as u16);
        let Ok(e) = extract_with(&labels, &spec, &ExtractOptions::default()) else {
            continue;
        };
        let q = e.mesh.quality();
        split += e.stats.split_cells;
        for p in &q.parts {
            if p.faces > 0 {
                assert!(p.closed_and_oriented, "trial {trial} {}", p.name);
                if e.stats.non_manifold_vertices == 0 {
                    assert!(p.vertex_manifold, "trial {trial} {}", p.name);
                }
            }
        }
        assert_eq!(q.duplicate_vertices, 0, "trial {trial}");
        assert_eq!(
            q.self_intersecting_pairs, e.stats.smoothing.intersections_left,
            "trial {trial}"
        );
        // Dense 4-label noise can leave a few intersecting pairs around split vertices (see
        // `SmoothStats::intersections_left`); smooth label maps and 2-label noise never do.
        if !noise || labels_n == 2 {
            assert_eq!(q.self_intersecting_pairs, 0, "trial {trial}");
        }
        left += e.stats.smoothing.intersections_left;
        untangled += e.stats.smoothing.untangled;
        // Unsmoothed: each part's volume is its voxel count, exactly where no vertex was split
        // off the voxel corner or inserted on a doubled edge.
        let raw = extract_with(&labels, &spec, &unsmoothed()).unwrap();
        let slack = 1e-3 + (raw.stats.split_cells + raw.stats.doubled_edges) as f64;
        for (i, p) in raw.mesh.quality().parts.iter().enumerate() {
            assert!(
                (p.volume - count(&labels, i as u16 + 1) as f64).abs() <= slack,
                "trial {trial} {}: {} vs {} slack {slack} {:?} {p:?}",
                p.name,
                p.volume,
                count(&labels, i as u16 + 1),
                raw.stats
            );
        }
        doubled += e.stats.doubled_edges;
        pinched += e.stats.non_manifold_vertices;
        if e.stats.non_manifold_vertices == 0
            && q.self_intersecting_pairs == 0
            && q.parts
                .iter()
                .all(|p| p.faces == 0 || (p.closed_and_oriented && p.vertex_manifold))
        {
            clean += 1;
        }
        with_non_manifold += (e.stats.non_manifold_vertices > 0) as usize;
    }
    println!(
        "random volumes: {with_non_manifold} of 60 with pinched vertices ({pinched} in all), {split} split cells, {doubled} doubled edges, {untangled} vertices untangled, {left} intersecting pairs left, {clean} fully valid"
    );
}

#[test]
fn decimation_keeps_walls_shared_and_parts_closed() {
    let labels = volume(
        [20, 14, 14],
        DMat4::from_scale(DVec3::new(1.0, 1.2, 0.8)),
        |p| {
            let (a, b) = (
                p.distance(DVec3::new(6.5, 6.5, 6.5)),
                p.distance(DVec3::new(12.5, 6.5, 6.5)),
            );
            if a <= 5.0 && p.x < 9.0 {
                1
            } else if b <= 5.0 {
                2
            } else {
                0
            }
        },
    );
    let spec = LabelSpec::from_labels([1, 2]);
    let mesh = extract(&labels, &spec).unwrap();
    let before = mesh.quality();
    assert!(before.is_valid(), "{:?}", before.problems());
    let (small, stats) = decimate(
        &mesh,
        &DecimateOptions {
            target_vertices: 300,
            ..Default::default()
        },
    )
    .unwrap();
    let q = small.quality();
    println!(
        "decimation: {} → {} vertices ({} collapses, early {}), volumes {:?} → {:?}, min angle {:.1}°",
        stats.vertices_before,
        stats.vertices_after,
        stats.collapses,
        stats.stopped_early,
        before.parts.iter().map(|p| p.volume).collect::<Vec<_>>(),
        q.parts.iter().map(|p| p.volume).collect::<Vec<_>>(),
        q.min_angle_deg
    );
    assert!(q.is_valid(), "{:?}", q.problems());
    assert!(small.num_vertices() <= 320);
    assert_eq!(small.classes, mesh.classes);
    assert!(small.faces_per_class().iter().all(|&n| n > 0));
    for (a, b) in before.parts.iter().zip(&q.parts) {
        assert!(
            (a.volume - b.volume).abs() < 0.1 * a.volume,
            "{} {}",
            a.volume,
            b.volume
        );
    }
    // The data template is the same pipeline in one call.
    let (t, _) = data_template(&labels, &spec, 300).unwrap();
    assert_eq!(t, small);
}

#[test]
fn decimated_three_wedges_stay_valid() {
    let labels = volume([20, 20, 16], DMat4::IDENTITY, |p| {
        let (x, y) = (p.x - 9.5, p.y - 9.5);
        if x * x + y * y > 64.0 || p.z < 2.0 || p.z > 13.0 {
            return 0;
        }
        1 + ((y.atan2(x).rem_euclid(2.0 * PI)) / (2.0 * PI / 3.0))
            .floor()
            .min(2.0) as u16
    });
    let (t, stats) = data_template(&labels, &LabelSpec::from_labels([1, 2, 3]), 250).unwrap();
    let q = t.quality();
    println!(
        "wedge template: {} → {} vertices",
        stats.vertices_before, stats.vertices_after
    );
    assert!(q.is_valid(), "{:?}", q.problems());
    assert_eq!(q.walls.len(), 3);
}

/// 512 distinct labels: refused by the labels limit before any meshing, naming it.
#[test]
fn a_volume_with_too_many_labels_is_refused_by_the_labels_limit() {
    let labels = LabelVolume::new([8, 8, 8], (1..=512).collect(), DMat4::IDENTITY).unwrap();
    let err = extract(&labels, &LabelSpec::from_volume(&labels)).unwrap_err();
    assert!(
        matches!(&err, SurfaceError::Limit(e) if e.limit == limits::MAX_SURFACE_LABELS),
        "{err}"
    );
    assert_eq!(
        err.to_string(),
        "labels to mesh is 512, the limit is 255 (printmesh::limits::MAX_SURFACE_LABELS)"
    );
}

/// 255 labels as noise: every pair touches, each pair would be a wall class. Refused by the
/// walls limit once the net has counted the pairs, before smoothing and the class table.
#[test]
fn a_volume_where_too_many_labels_touch_is_refused_by_the_walls_limit() {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
    let data: Vec<u16> = (0..24 * 24 * 24)
        .map(|_| rng.random_range(1..=255))
        .collect();
    let labels = LabelVolume::new([24, 24, 24], data, DMat4::IDENTITY).unwrap();
    let err = extract(&labels, &LabelSpec::from_volume(&labels)).unwrap_err();
    let SurfaceError::Limit(e) = &err else {
        panic!("expected the walls limit, got {err}");
    };
    assert_eq!(e.limit, limits::MAX_WALLS);
    assert!(e.value > 4096);
    assert!(
        err.to_string()
            .starts_with("walls (touching pairs of labels) of the surface is ")
            && err
                .to_string()
                .ends_with(", the limit is 4096 (printmesh::limits::MAX_WALLS)"),
        "{err}"
    );
}

/// `printmesh surface`: a many-label volume is refused naming the limit, and a `--labels`
/// file is read only up to MAX_SPEC_FILE_BYTES (a sparse 10 GB file is refused by its size).
#[test]
fn surface_cli_refuses_many_labels_and_oversize_label_specs() {
    let dir = tempfile::tempdir().unwrap();
    let nii = dir.path().join("many.nii.gz");
    let v =
        printmesh::volume::Volume::new([8, 8, 8], (1..=512u16).collect(), DMat4::IDENTITY).unwrap();
    std::fs::write(
        &nii,
        printmesh::volume::write_nifti(&v, &printmesh::volume::WriteOptions { gzip: true })
            .unwrap(),
    )
    .unwrap();
    let glb = dir.path().join("s.glb");
    let surface = |extra: &[&std::path::Path]| {
        let run = Command::new(env!("CARGO_BIN_EXE_printmesh"))
            .arg("surface")
            .arg(&nii)
            .args(extra)
            .arg("-o")
            .arg(&glb)
            .output()
            .unwrap();
        assert!(!run.status.success());
        String::from_utf8_lossy(&run.stderr).into_owned()
    };
    let stderr = surface(&[]);
    assert!(
        stderr.contains(
            "labels to mesh is 512, the limit is 255 (printmesh::limits::MAX_SURFACE_LABELS)"
        ),
        "{stderr}"
    );
    let huge = dir.path().join("labels.json");
    std::fs::File::create(&huge)
        .unwrap()
        .set_len(10 << 30)
        .unwrap();
    let stderr = surface(&[std::path::Path::new("--labels"), &huge]);
    assert!(
        stderr.contains(
            "labels.json in bytes is 10737418240, the limit is 4194304 \
             (printmesh::limits::MAX_SPEC_FILE_BYTES)"
        ),
        "{stderr}"
    );
    assert!(!glb.exists());
}
