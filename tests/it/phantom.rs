//! Properties of the synthetic phantoms, each computed here from the volumes themselves:
//! parts present and in one 6-connected piece, which parts share walls (and how much), which
//! must never touch, volumes in mL, anatomical placement in RAS, image contrast and noise,
//! spacing and affine, determinism, and errors for bad options.

use std::time::Instant;

use glam::DVec3;
use printmesh::phantom::{Modality, Phantom, PhantomError, PhantomOptions, Tissue, generate};
use printmesh::template::Organ;

fn make(organ: Organ, seed: u64, opts: &PhantomOptions) -> Phantom {
    let t = Instant::now();
    let p = generate(organ, seed, opts).unwrap_or_else(|e| panic!("{organ:?} seed {seed}: {e}"));
    println!(
        "generated {} seed {seed} {:?} in {:.0} ms",
        organ.name(),
        p.labels.dims,
        t.elapsed().as_secs_f64() * 1e3
    );
    p
}

/// Everything the tests look at, measured on the label volume.
struct Measure {
    parts: usize,
    /// Voxels per label (index 0 = background).
    count: Vec<usize>,
    /// Face-adjacent contact area (mm²) between labels a < b: contact[a][b].
    contact: Vec<Vec<f64>>,
    /// Whether labels a, b are 26-neighbours anywhere.
    near: Vec<Vec<bool>>,
    /// 6-connected components per label.
    components: Vec<usize>,
    /// Label voxels on the outer faces of the grid.
    on_border: usize,
    /// World centroid (mm) per label.
    centroid: Vec<DVec3>,
    voxel_ml: f64,
}

impl Measure {
    fn ml(&self, l: usize) -> f64 {
        self.count[l] as f64 * self.voxel_ml
    }
    fn area(&self, a: usize, b: usize) -> f64 {
        self.contact[a.min(b)][a.max(b)]
    }
    fn touch26(&self, a: usize, b: usize) -> bool {
        self.near[a.min(b)][a.max(b)]
    }
}

fn measure(p: &Phantom) -> Measure {
    let v = &p.labels;
    let [nx, ny, nz] = v.dims;
    let parts = p.parts.len();
    let sp = v.spacing();
    let face = [sp.y * sp.z, sp.x * sp.z, sp.x * sp.y];
    let mut count = vec![0usize; parts + 1];
    let mut contact = vec![vec![0.0; parts + 1]; parts + 1];
    let mut near = vec![vec![false; parts + 1]; parts + 1];
    let mut on_border = 0;
    let mut sum = vec![DVec3::ZERO; parts + 1];
    for k in 0..nz {
        for j in 0..ny {
            for i in 0..nx {
                let l = v.get(i, j, k) as usize;
                assert!(l <= parts, "label {l} out of range");
                count[l] += 1;
                if l == 0 {
                    continue;
                }
                sum[l] += v.voxel_to_world(DVec3::new(i as f64, j as f64, k as f64));
                if i == 0 || j == 0 || k == 0 || i + 1 == nx || j + 1 == ny || k + 1 == nz {
                    on_border += 1;
                }
                for (axis, (di, dj, dk)) in
                    [(1, 0, 0), (0, 1, 0), (0, 0, 1)].into_iter().enumerate()
                {
                    if i + di < nx && j + dj < ny && k + dk < nz {
                        let m = v.get(i + di, j + dj, k + dk) as usize;
                        if m != l && m != 0 {
                            contact[l.min(m)][l.max(m)] += face[axis];
                        }
                    }
                }
                for dk in -1i64..=1 {
                    for dj in -1i64..=1 {
                        for di in -1i64..=1 {
                            let (a, b, c) = (i as i64 + di, j as i64 + dj, k as i64 + dk);
                            if a < 0
                                || b < 0
                                || c < 0
                                || a >= nx as i64
                                || b >= ny as i64
                                || c >= nz as i64
                            {
                                continue;
                            }
                            let m = v.get(a as usize, b as usize, c as usize) as usize;
                            if m != l && m != 0 {
                                near[l.min(m)][l.max(m)] = true;
                            }
                        }
                    }
                }
            }
        }
    }
    let components = (0..=parts)
        .map(|l| {
            if l == 0 {
                0
            } else {
                components_of(p, l as u16)
            }
        })
        .collect();
    let centroid = (0..=parts)
        .map(|l| {
            if count[l] > 0 {
                sum[l] / count[l] as f64
            } else {
                DVec3::ZERO
            }
        })
        .collect();
    Measure {
        parts,
        count,
        contact,
        near,
        components,
        on_border,
        centroid,
        voxel_ml: sp.x * sp.y * sp.z / 1000.0,
    }
}

/// Number of 6-connected components of `label` (breadth-first search).
fn components_of(p: &Phantom, label: u16) -> usize {
    let v = &p.labels;
    let [nx, ny, nz] = v.dims;
    let mut seen = vec![false; v.len()];
    let mut n = 0;
    let mut queue = std::collections::VecDeque::new();
    for start in 0..v.len() {
        if v.data[start] != label || seen[start] {
            continue;
        }
        n += 1;
        seen[start] = true;
        queue.push_back(start);
        while let Some(idx) = queue.pop_front() {
            let (i, j, k) = (idx % nx, (idx / nx) % ny, idx / (nx * ny));
            let mut visit = |ok: bool, nb: usize| {
                if ok && v.data[nb] == label && !seen[nb] {
                    seen[nb] = true;
                    queue.push_back(nb);
                }
            };
            visit(i > 0, idx.wrapping_sub(1));
            visit(i + 1 < nx, idx + 1);
            visit(j > 0, idx.wrapping_sub(nx));
            visit(j + 1 < ny, idx + nx);
            visit(k > 0, idx.wrapping_sub(nx * ny));
            visit(k + 1 < nz, idx + nx * ny);
        }
    }
    n
}

fn check_common(p: &Phantom, m: &Measure, what: &str) {
    for l in 1..=m.parts {
        assert!(m.count[l] > 0, "{what}: part {} missing", p.parts[l - 1].1);
        assert_eq!(
            m.components[l],
            1,
            "{what}: part {} is in {} pieces",
            p.parts[l - 1].1,
            m.components[l]
        );
    }
    assert_eq!(
        m.on_border, 0,
        "{what}: the organ is cut by the field of view"
    );
}

fn print_volumes(p: &Phantom, m: &Measure, what: &str) {
    let vols: Vec<String> = p
        .parts
        .iter()
        .map(|&(l, n)| format!("{n} {:.1}", m.ml(l as usize)))
        .collect();
    let sp = p.labels.spacing();
    println!(
        "{what}: spacing [{:.2} {:.2} {:.2}] mm, volumes (mL): {}",
        sp.x,
        sp.y,
        sp.z,
        vols.join(", ")
    );
}

const LV: usize = 1;
const RV: usize = 2;
const LA: usize = 3;
const RA: usize = 4;

#[test]
fn heart_chambers_have_anatomical_walls_sizes_and_placement() {
    for seed in 0..5 {
        let p = make(Organ::Heart, seed, &PhantomOptions::default());
        check_heart_anatomy(&p, &measure(&p), &format!("heart seed {seed}"), 1.0);
    }
}

/// Wider anatomy (`anatomy_variation` 2.5, the most allowed) keeps every wall, separation and placement rule of
/// the heart, and really spreads the cases out: chamber volumes and the atria's share vary
/// more over the same seeds than by default.
#[test]
fn wider_heart_anatomy_keeps_the_rules_and_varies_more() {
    let wide = PhantomOptions {
        anatomy_variation: 2.5,
        ..Default::default()
    };
    let spread = |opts: &PhantomOptions, check: bool| {
        let (mut lv, mut atria) = (Vec::new(), Vec::new());
        for seed in 0..8 {
            let p = make(Organ::Heart, seed, opts);
            let m = measure(&p);
            if check {
                check_heart_anatomy(&p, &m, &format!("heart seed {seed} variation 2.5"), 2.5);
            }
            lv.push(m.ml(LV));
            atria.push(m.ml(LA) / m.ml(RA));
        }
        (std_dev(&lv), std_dev(&atria))
    };
    let (lv_default, atria_default) = spread(&PhantomOptions::default(), false);
    let (lv_wide, atria_wide) = spread(&wide, true);
    println!(
        "std over seeds 0-7: LV {lv_default:.1} -> {lv_wide:.1} mL, LA/RA {atria_default:.3} -> {atria_wide:.3}"
    );
    assert!(lv_wide > 1.5 * lv_default, "LV volumes did not spread out");
    assert!(
        atria_wide > 1.5 * atria_default,
        "atrial proportions did not spread out"
    );
}

fn std_dev(v: &[f64]) -> f64 {
    let m = mean(v);
    (v.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / v.len() as f64).sqrt()
}

/// The heart's anatomical rules on one phantom; `widen` (the case's `anatomy_variation`)
/// widens the volume and length ranges as the chamber sizes it draws widen.
fn check_heart_anatomy(p: &Phantom, m: &Measure, what: &str, widen: f64) {
    check_common(p, m, what);
    print_volumes(p, m, what);
    println!(
        "{what}: walls (mm²) LV|RV {:.0}, LV|LA {:.0}, RV|RA {:.0}, LA|RA {:.0}",
        m.area(LV, RV),
        m.area(LV, LA),
        m.area(RV, RA),
        m.area(LA, RA)
    );
    // A size factor g drawn `widen` times as far from 1 scales areas by g², volumes by g³.
    let (small, large) = (1.0 - 0.1 * (widen - 1.0), 1.0 + 0.1 * (widen - 1.0));
    // Shared walls: septum, mitral and tricuspid planes, atrial septum.
    assert!(
        m.area(LV, RV) > 3000.0 * small * small,
        "{what}: interventricular septum {:.0} mm²",
        m.area(LV, RV)
    );
    assert!(
        m.area(LV, LA) > 800.0 * small * small,
        "{what}: mitral plane {:.0} mm²",
        m.area(LV, LA)
    );
    assert!(
        m.area(RV, RA) > 350.0 * small * small,
        "{what}: tricuspid plane {:.0} mm²",
        m.area(RV, RA)
    );
    assert!(
        m.area(LA, RA) > 350.0 * small * small,
        "{what}: atrial septum {:.0} mm²",
        m.area(LA, RA)
    );
    // LV–RA and RV–LA are separated (aortic root, fibrous body, AV-groove fat): not even
    // diagonal neighbours, so no surface extractor can join them.
    assert!(!m.touch26(LV, RA), "{what}: LV touches RA");
    assert!(!m.touch26(RV, LA), "{what}: RV touches LA");
    // Volumes (LV includes its myocardium).
    for (l, lo, hi) in [
        (LV, 150.0, 350.0),
        (RV, 80.0, 250.0),
        (LA, 35.0, 120.0),
        (RA, 35.0, 130.0),
    ] {
        let (lo, hi) = (lo * small.powi(3), hi * large.powi(3));
        let v = m.ml(l);
        assert!(
            v > lo && v < hi,
            "{what}: {} = {v:.1} mL outside [{lo}, {hi}]",
            p.parts[l - 1].1
        );
    }
    // RAS placement: LV left (−x) of RV, RV anterior, atria above their ventricles, LA the
    // most posterior chamber, RA right of LA.
    let c = &m.centroid;
    assert!(c[LV].x < c[RV].x - 5.0, "{what}: LV not left of RV");
    assert!(c[RV].y > c[LV].y + 5.0, "{what}: RV not anterior to LV");
    // Widened, the flattest long axis (15° above the axial plane, before the random pose)
    // brings an atrium's centroid close to its ventricle's height: it must still be above.
    let above = if widen > 1.0 { 0.0 } else { 5.0 };
    assert!(
        c[LA].z > c[LV].z + above && c[RA].z > c[RV].z + above,
        "{what}: atria not above ventricles"
    );
    assert!(
        c[LA].y < c[LV].y && c[LA].y < c[RV].y && c[LA].y < c[RA].y,
        "{what}: LA not the most posterior"
    );
    assert!(c[RA].x > c[LA].x + 5.0, "{what}: RA not right of LA");
    // LV long axis ~8–9 cm: the largest extent of the LV label along its axis.
    let lv_len = lv_length(p);
    let (short, long) = (70.0 * small, 110.0 * large);
    assert!(
        (short..long).contains(&lv_len),
        "{what}: LV length {lv_len:.1} mm"
    );
}

/// Length of the LV label along its longest direction (max distance from the centroid ×2 is
/// too crude; use the max projected spread over a few directions).
fn lv_length(p: &Phantom) -> f64 {
    let v = &p.labels;
    let pts: Vec<DVec3> = (0..v.len())
        .filter(|&i| v.data[i] == LV as u16)
        .map(|i| {
            let [nx, ny, _] = v.dims;
            v.voxel_to_world(DVec3::new(
                (i % nx) as f64,
                ((i / nx) % ny) as f64,
                (i / (nx * ny)) as f64,
            ))
        })
        .collect();
    // Farthest pair through two sweeps (exact enough for convex-ish shapes).
    let far = |from: DVec3| {
        pts.iter().copied().fold((from, 0.0), |b, q| {
            if q.distance(from) > b.1 {
                (q, q.distance(from))
            } else {
                b
            }
        })
    };
    let (a, _) = far(pts[0]);
    far(a).1
}

#[test]
fn heart_lv_label_holds_a_darker_myocardium_ring() {
    let p = make(Organ::Heart, 11, &PhantomOptions::default());
    let (mut myo, mut blood) = (Vec::new(), Vec::new());
    for i in 0..p.labels.len() {
        if p.labels.data[i] == LV as u16 {
            match Tissue::from_u8(p.tissue.data[i]) {
                Some(Tissue::Myocardium) => myo.push(p.image.data[i] as f64),
                Some(Tissue::ArterialBlood) => blood.push(p.image.data[i] as f64),
                other => panic!("LV voxel of tissue {other:?}"),
            }
        }
    }
    let frac = myo.len() as f64 / (myo.len() + blood.len()) as f64;
    assert!(
        (0.3..0.7).contains(&frac),
        "myocardium is {frac:.2} of the LV label"
    );
    let (mm, mb) = (mean(&myo), mean(&blood));
    println!("LV myocardium {mm:.0} HU, blood pool {mb:.0} HU");
    assert!(mb - mm > 130.0, "blood {mb:.0} vs myocardium {mm:.0} HU");
    // Every chamber is brighter than the background around it (lungs, fat, muscle).
    let m = measure(&p);
    let bg = mean_where(&p, |l, _| l == 0);
    for l in 1..=m.parts {
        let ml = mean_where(&p, |x, _| x as usize == l);
        assert!(
            ml > bg + 150.0,
            "{}: {ml:.0} HU vs background {bg:.0}",
            p.parts[l - 1].1
        );
    }
}

fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len().max(1) as f64
}

fn mean_where(p: &Phantom, f: impl Fn(u16, u8) -> bool) -> f64 {
    let v: Vec<f64> = (0..p.labels.len())
        .filter(|&i| f(p.labels.data[i], p.tissue.data[i]))
        .map(|i| p.image.data[i] as f64)
        .collect();
    mean(&v)
}

#[test]
fn hippocampus_is_a_curved_body_split_across_its_long_axis() {
    for seed in 0..6 {
        let p = make(Organ::Hippocampus, seed, &PhantomOptions::default());
        let m = measure(&p);
        let what = format!("hippocampus seed {seed}");
        check_common(&p, &m, &what);
        print_volumes(&p, &m, &what);
        assert!(
            m.area(1, 2) > 40.0,
            "{what}: anterior|posterior wall {:.0} mm²",
            m.area(1, 2)
        );
        for l in [1, 2] {
            assert!(
                (0.6..3.0).contains(&m.ml(l)),
                "{what}: part {l} {:.2} mL",
                m.ml(l)
            );
        }
        let total = m.ml(1) + m.ml(2);
        assert!((2.0..5.0).contains(&total), "{what}: total {total:.2} mL");
        assert!(
            m.centroid[1].y > m.centroid[2].y + 5.0,
            "{what}: head not anterior"
        );

        // Shape: long axis ~4 cm, ~1 cm thick, curved, head thicker than body + tail.
        let pts = |l: u16| -> Vec<DVec3> {
            let v = &p.labels;
            let [nx, ny, _] = v.dims;
            (0..v.len())
                .filter(|&i| v.data[i] == l)
                .map(|i| {
                    v.voxel_to_world(DVec3::new(
                        (i % nx) as f64,
                        ((i / nx) % ny) as f64,
                        (i / (nx * ny)) as f64,
                    ))
                })
                .collect()
        };
        let (ant, post) = (pts(1), pts(2));
        let all: Vec<DVec3> = ant.iter().chain(&post).copied().collect();
        let far = |set: &[DVec3], from: DVec3| {
            set.iter().copied().fold((from, 0.0), |b, q| {
                if q.distance(from) > b.1 {
                    (q, q.distance(from))
                } else {
                    b
                }
            })
        };
        let (a, _) = far(&all, m.centroid[1]); // the far end of the tail
        let (b, len) = far(&all, a); // the tip of the head
        assert!((32.0..58.0).contains(&len), "{what}: length {len:.1} mm");
        let thick = (4.0 * total * 1000.0 / (std::f64::consts::PI * len)).sqrt();
        assert!(
            (6.0..15.0).contains(&thick),
            "{what}: mean thickness {thick:.1} mm"
        );
        let axis = (b - a).normalize();
        let c = all.iter().copied().sum::<DVec3>() / all.len() as f64;
        let off = (c - a - axis * (c - a).dot(axis)).length();
        assert!(
            off > 1.5,
            "{what}: centroid {off:.2} mm off the chord: not curved"
        );
        let span = |set: &[DVec3]| {
            let t: Vec<f64> = set.iter().map(|q| (*q - a).dot(axis)).collect();
            t.iter().cloned().fold(f64::MIN, f64::max) - t.iter().cloned().fold(f64::MAX, f64::min)
        };
        let (area_a, area_p) = (
            m.ml(1) * 1000.0 / span(&ant),
            m.ml(2) * 1000.0 / span(&post),
        );
        println!(
            "{what}: length {len:.1} mm, thickness {thick:.1} mm, bend {off:.1} mm, cross-sections head {area_a:.0} / body {area_p:.0} mm²"
        );
        assert!(
            area_a > area_p,
            "{what}: head not thicker ({area_a:.0} vs {area_p:.0} mm²)"
        );
    }
}

#[test]
fn hippocampus_image_has_t1_contrast_and_requested_noise() {
    // Without jitter, blur, bias and noise every voxel has its tissue's nominal T1 value.
    let clean = PhantomOptions {
        intensity_jitter: 0.0,
        blur: 0.0,
        bias: Some(0.0),
        noise: Some(0.0),
        ..Default::default()
    };
    let c = make(Organ::Hippocampus, 3, &clean);
    assert_eq!(c.modality, Modality::Mri);
    for i in 0..c.image.len() {
        let t = Tissue::from_u8(c.tissue.data[i]).expect("valid tissue code");
        assert_eq!(c.image.data[i], t.nominal(Modality::Mri) as f32);
        if c.labels.data[i] != 0 {
            assert_eq!(t, Tissue::GreyMatter);
        }
    }
    let (wm, gm, csf) = (
        Tissue::WhiteMatter.nominal(Modality::Mri),
        Tissue::GreyMatter.nominal(Modality::Mri),
        Tissue::Csf.nominal(Modality::Mri),
    );
    assert!(
        wm > 1.4 * gm && gm > 3.0 * csf,
        "T1 ordering white > grey > CSF"
    );
    for t in [Tissue::WhiteMatter, Tissue::GreyMatter, Tissue::Csf] {
        assert!(
            c.tissue.data.iter().filter(|&&x| x == t as u8).count() > 500,
            "too little {}",
            t.name()
        );
    }

    // Default realism (blur, bias, Rician noise of σ = 16): the contrast survives.
    let opts = PhantomOptions {
        noise: Some(16.0),
        ..Default::default()
    };
    let p = make(Organ::Hippocampus, 3, &opts);
    let inside = mean_where(&p, |l, _| l != 0);
    let wm = mean_where(&p, |l, t| l == 0 && t == Tissue::WhiteMatter as u8);
    let csf = mean_where(&p, |l, t| l == 0 && t == Tissue::Csf as u8);
    println!("MRI means: hippocampus {inside:.0}, white matter {wm:.0}, CSF {csf:.0}");
    assert!(
        wm > inside * 1.2 && inside > csf + 150.0,
        "contrast wm {wm:.0} gm {inside:.0} csf {csf:.0}"
    );
    // Noise in homogeneous white matter from neighbour differences (insensitive to bias).
    let sigma = local_noise(&p, Tissue::WhiteMatter);
    println!("measured noise {sigma:.2} (requested 16)");
    assert!((sigma - 16.0).abs() < 1.6, "noise {sigma:.2}");
}

/// σ from differences of x-neighbours that both lie 4+ voxels deep inside `tissue` (so the
/// blur saw only that tissue): var(a − b) = 2σ².
fn local_noise(p: &Phantom, tissue: Tissue) -> f64 {
    let [nx, ny, nz] = p.tissue.dims;
    let t = tissue as u8;
    let mut deep: Vec<bool> = p.tissue.data.iter().map(|&x| x == t).collect();
    for _ in 0..4 {
        let prev = deep.clone();
        for k in 0..nz {
            for j in 0..ny {
                for i in 0..nx {
                    let idx = i + nx * (j + ny * k);
                    if !prev[idx] {
                        continue;
                    }
                    let mut ok = i > 0 && j > 0 && k > 0 && i + 1 < nx && j + 1 < ny && k + 1 < nz;
                    if ok {
                        ok = [
                            idx - 1,
                            idx + 1,
                            idx - nx,
                            idx + nx,
                            idx - nx * ny,
                            idx + nx * ny,
                        ]
                        .iter()
                        .all(|&n| prev[n]);
                    }
                    deep[idx] = ok;
                }
            }
        }
    }
    let (mut s2, mut n) = (0.0, 0usize);
    for idx in 0..deep.len() - 1 {
        if deep[idx] && deep[idx + 1] && (idx + 1) % nx != 0 {
            let d = p.image.data[idx] as f64 - p.image.data[idx + 1] as f64;
            s2 += d * d;
            n += 1;
        }
    }
    assert!(n > 500, "only {n} homogeneous voxel pairs");
    (s2 / n as f64 / 2.0).sqrt()
}

const LR: usize = 1;
const MR: usize = 2;
const UR: usize = 3;
const LL: usize = 4;
const UL: usize = 5;

#[test]
fn lungs_have_five_lobes_with_fissures_and_stay_apart() {
    for seed in 0..5 {
        let p = make(Organ::Lungs, seed, &PhantomOptions::default());
        let m = measure(&p);
        let what = format!("lungs seed {seed}");
        check_common(&p, &m, &what);
        print_volumes(&p, &m, &what);
        // Fissures: oblique (LR|MR, LR|UR), horizontal (MR|UR), left oblique (LL|UL).
        for (a, b, min) in [
            (LR, MR, 3000.0),
            (LR, UR, 3000.0),
            (MR, UR, 3000.0),
            (LL, UL, 8000.0),
        ] {
            assert!(
                m.area(a, b) > min,
                "{what}: {}|{} {:.0} mm²",
                p.parts[a - 1].1,
                p.parts[b - 1].1,
                m.area(a, b)
            );
        }
        // The two lungs never touch, not even diagonally.
        for r in [LR, MR, UR] {
            for l in [LL, UL] {
                assert!(
                    !m.touch26(r, l),
                    "{what}: {} touches {}",
                    p.parts[r - 1].1,
                    p.parts[l - 1].1
                );
            }
        }
        // The three right fissures meet along a line: 2×2×2 blocks holding LR, MR and UR.
        let junction = triple_blocks(&p, [LR as u16, MR as u16, UR as u16]);
        assert!(
            junction >= 5,
            "{what}: fissure junction has {junction} blocks"
        );
        // Volumes: right larger than left, middle lobe the smallest.
        let right = m.ml(LR) + m.ml(MR) + m.ml(UR);
        let left = m.ml(LL) + m.ml(UL);
        println!(
            "{what}: right {right:.0} mL, left {left:.0} mL, fissure junction {junction} blocks"
        );
        assert!(right > left, "{what}: right {right:.0} <= left {left:.0}");
        assert!(
            (3500.0..8500.0).contains(&(right + left)),
            "{what}: total {:.0} mL",
            right + left
        );
        for l in [LR, UR, LL, UL] {
            assert!(m.ml(l) > m.ml(MR), "{what}: middle lobe not the smallest");
            assert!(
                (500.0..2600.0).contains(&m.ml(l)),
                "{what}: {} {:.0} mL",
                p.parts[l - 1].1,
                m.ml(l)
            );
        }
        assert!(
            (150.0..800.0).contains(&m.ml(MR)),
            "{what}: MR {:.0} mL",
            m.ml(MR)
        );
        // RAS placement: right lobes at +x, lower lobes posterior-inferior, middle anterior.
        let c = &m.centroid;
        assert!(
            c[LR].x > c[LL].x + 100.0 && c[UR].x > c[UL].x + 100.0,
            "{what}: sides"
        );
        assert!(
            c[UR].z > c[LR].z && c[UL].z > c[LL].z,
            "{what}: upper lobes not above lower"
        );
        assert!(
            c[LR].y < c[MR].y && c[LL].y < c[UL].y,
            "{what}: lower lobes not posterior"
        );
        assert!(
            c[MR].z < c[UR].z && c[MR].y > c[UR].y,
            "{what}: middle lobe not anterior-inferior"
        );
    }
}

fn triple_blocks(p: &Phantom, want: [u16; 3]) -> usize {
    let v = &p.labels;
    let [nx, ny, nz] = v.dims;
    let mut n = 0;
    for k in 0..nz - 1 {
        for j in 0..ny - 1 {
            for i in 0..nx - 1 {
                let mut has = [false; 3];
                for c in 0..8 {
                    let l = v.get(i + (c & 1), j + ((c >> 1) & 1), k + (c >> 2));
                    for (h, w) in has.iter_mut().zip(want) {
                        *h |= l == w;
                    }
                }
                n += has.iter().all(|&h| h) as usize;
            }
        }
    }
    n
}

#[test]
fn lung_ct_has_intended_hounsfield_units_and_noise() {
    // No jitter, blur or noise: each tissue has exactly its nominal value.
    let clean = PhantomOptions {
        intensity_jitter: 0.0,
        blur: 0.0,
        noise: Some(0.0),
        ..Default::default()
    };
    let p = make(Organ::Lungs, 4, &clean);
    for i in 0..p.image.len() {
        let t = Tissue::from_u8(p.tissue.data[i]).expect("valid tissue code");
        assert_eq!(
            p.image.data[i],
            t.nominal(Modality::Ct) as f32,
            "voxel {i} ({})",
            t.name()
        );
    }
    assert_eq!(Tissue::Lung.nominal(Modality::Ct), -850.0);
    assert_eq!(Tissue::Bone.nominal(Modality::Ct), 700.0);
    let lung = mean_where(&p, |l, _| l != 0);
    let bg = mean_where(&p, |l, _| l == 0);
    println!("lung labels {lung:.0} HU, background {bg:.0} HU");
    assert!(
        (-870.0..-700.0).contains(&lung),
        "lung mean {lung:.0} HU (vessels and pleura included)"
    );
    for t in [
        Tissue::Lung,
        Tissue::Fat,
        Tissue::Muscle,
        Tissue::Bone,
        Tissue::LungVessel,
        Tissue::Pleura,
        Tissue::Air,
    ] {
        assert!(
            p.tissue.data.contains(&(t as u8)),
            "no {} in the chest",
            t.name()
        );
    }

    // Noise: the same seed with and without noise differs by white noise of the requested σ.
    let base = PhantomOptions {
        noise: Some(0.0),
        ..Default::default()
    };
    let noisy = PhantomOptions {
        noise: Some(30.0),
        ..Default::default()
    };
    let (a, b) = (make(Organ::Lungs, 4, &base), make(Organ::Lungs, 4, &noisy));
    assert_eq!(a.labels, b.labels, "noise must not change the anatomy");
    let d: Vec<f64> = a
        .image
        .data
        .iter()
        .zip(&b.image.data)
        .filter(|(x, _)| **x > -990.0)
        .map(|(x, y)| (*y - *x) as f64)
        .collect();
    let m = mean(&d);
    let sd = (d.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / d.len() as f64).sqrt();
    println!("noise: mean {m:.3}, sd {sd:.2} (requested 30)");
    assert!(
        m.abs() < 0.5 && (sd - 30.0).abs() < 0.6,
        "noise mean {m:.3} sd {sd:.2}"
    );
}

#[test]
fn same_seed_same_bytes_and_seeds_differ() {
    for organ in Organ::ALL {
        let opts = PhantomOptions {
            grid: Some([40, 40, 40]),
            ..Default::default()
        };
        let a = make(organ, 42, &opts);
        let b = make(organ, 42, &opts);
        assert!(a == b, "{organ:?}: same seed gave different phantoms");
        let c = make(organ, 43, &opts);
        assert_ne!(
            a.labels.data, c.labels.data,
            "{organ:?}: seeds 42 and 43 give the same labels"
        );
        assert_ne!(a.image.data, c.image.data);
        assert_ne!(
            a.labels.affine, c.labels.affine,
            "{organ:?}: spacing/pose did not vary"
        );
    }
}

/// FNV-1a over the label, image and affine bytes, so any change in output on any platform shows.
fn digest(p: &Phantom) -> u64 {
    let labels = p.labels.data.iter().flat_map(|v| v.to_le_bytes());
    let image = p.image.data.iter().flat_map(|v| v.to_bits().to_le_bytes());
    let affine = p
        .labels
        .affine
        .to_cols_array()
        .into_iter()
        .flat_map(|v| v.to_bits().to_le_bytes());
    labels
        .chain(image)
        .chain(affine)
        .fold(0xcbf2_9ce4_8422_2325u64, |h, b| {
            (h ^ b as u64).wrapping_mul(0x0000_0100_0000_01b3)
        })
}

/// Pinned outputs: the generator is specified to give these exact bytes on every platform
/// (only IEEE-exact arithmetic). A deliberate change to the generator updates them.
#[test]
fn output_bytes_are_pinned() {
    let opts = PhantomOptions {
        grid: Some([32, 32, 32]),
        ..Default::default()
    };
    let got: Vec<(Organ, u64)> = Organ::ALL
        .iter()
        .map(|&o| (o, digest(&make(o, 7, &opts))))
        .collect();
    for (o, d) in &got {
        println!("{o:?} digest {d:#018x}");
    }
    let pinned = [
        (Organ::Heart, 0x9101_4c6f_9f2f_8acfu64),
        (Organ::Hippocampus, 0xeb4a_6c9c_a1ea_dc02),
        (Organ::Lungs, 0x9c1e_d7f6_1ad9_4088),
    ];
    assert_eq!(got, pinned);
}

#[test]
fn spacing_is_anisotropic_and_in_the_affine() {
    let p = make(Organ::Heart, 5, &PhantomOptions::default());
    let a = p.labels.affine;
    let sp = p.labels.spacing();
    // Diagonal affine (scanner axes = RAS axes), in-plane square pixels, thicker slices.
    assert_eq!(a.x_axis.y, 0.0);
    assert_eq!(a.y_axis.z, 0.0);
    assert_eq!(a.z_axis.x, 0.0);
    assert!(a.x_axis.x > 0.0 && a.y_axis.y > 0.0 && a.z_axis.z > 0.0);
    assert_eq!(sp.x, sp.y);
    assert!(
        sp.z >= 1.2 * sp.x - 1e-12 && sp.z > sp.x,
        "slice {:.2} vs in-plane {:.2}",
        sp.z,
        sp.x
    );
    assert_eq!(p.image.affine, a);
    assert_eq!(p.tissue.affine, a);
    assert_eq!(p.labels.orientation_code(), "RAS");

    // Explicit spacing is used as given.
    let opts = PhantomOptions {
        spacing: Some([2.2, 2.2, 3.0]),
        ..Default::default()
    };
    let q = make(Organ::Heart, 5, &opts);
    assert_eq!(q.labels.spacing(), DVec3::new(2.2, 2.2, 3.0));
    let mq = measure(&q);
    check_common(&q, &mq, "heart with explicit spacing");
}

#[test]
fn flipped_axes_mirror_voxels_but_not_anatomy() {
    let base = make(
        Organ::Heart,
        9,
        &PhantomOptions {
            grid: Some([48, 48, 40]),
            ..Default::default()
        },
    );
    let flip = make(
        Organ::Heart,
        9,
        &PhantomOptions {
            grid: Some([48, 48, 40]),
            flip_axes: [true, true, false],
            ..Default::default()
        },
    );
    assert_eq!(flip.labels.orientation_code(), "LPS");
    assert!(!flip.labels.is_mirroring());
    let [nx, ny, nz] = base.labels.dims;
    for k in 0..nz {
        for j in 0..ny {
            for i in 0..nx {
                assert_eq!(
                    base.labels.get(i, j, k),
                    flip.labels.get(nx - 1 - i, ny - 1 - j, k)
                );
            }
        }
    }
    let mirror = make(
        Organ::Heart,
        9,
        &PhantomOptions {
            grid: Some([48, 48, 40]),
            flip_axes: [true, false, false],
            ..Default::default()
        },
    );
    assert!(mirror.labels.is_mirroring());
    let (mb, mm) = (measure(&base), measure(&mirror));
    for l in 1..=4 {
        assert!(
            mb.centroid[l].distance(mm.centroid[l]) < 1e-9,
            "world centroid of part {l} moved"
        );
    }
}

#[test]
fn anatomy_does_not_depend_on_the_grid() {
    // Same seed on two grids (one not cubic): the same organ in world space, sampled finer.
    let coarse = make(
        Organ::Heart,
        2,
        &PhantomOptions {
            grid: Some([64, 64, 64]),
            ..Default::default()
        },
    );
    let fine = make(
        Organ::Heart,
        2,
        &PhantomOptions {
            grid: Some([120, 112, 100]),
            ..Default::default()
        },
    );
    let (a, b) = (measure(&coarse), measure(&fine));
    for l in 1..=4 {
        let d = a.centroid[l].distance(b.centroid[l]);
        let r = a.ml(l) / b.ml(l);
        assert!(
            d < 2.0 && (r - 1.0).abs() < 0.1,
            "part {l}: centroid moved {d:.2} mm, volume ratio {r:.3}"
        );
    }
}

#[test]
fn bad_options_are_errors_with_messages() {
    let bad: Vec<(PhantomOptions, &str)> = vec![
        (
            PhantomOptions {
                grid: Some([0, 96, 96]),
                ..Default::default()
            },
            "grid",
        ),
        (
            PhantomOptions {
                grid: Some([8, 96, 96]),
                ..Default::default()
            },
            "grid",
        ),
        (
            PhantomOptions {
                grid: Some([4096, 96, 96]),
                ..Default::default()
            },
            "grid",
        ),
        (
            PhantomOptions {
                grid: Some([1024, 1024, 1024]),
                ..Default::default()
            },
            "exceed",
        ),
        (
            PhantomOptions {
                noise: Some(f64::NAN),
                ..Default::default()
            },
            "noise",
        ),
        (
            PhantomOptions {
                noise: Some(-1.0),
                ..Default::default()
            },
            "noise",
        ),
        (
            PhantomOptions {
                blur: f64::INFINITY,
                ..Default::default()
            },
            "blur",
        ),
        (
            PhantomOptions {
                bias: Some(f64::NAN),
                ..Default::default()
            },
            "bias",
        ),
        (
            PhantomOptions {
                deformation: -0.5,
                ..Default::default()
            },
            "deformation",
        ),
        (
            PhantomOptions {
                intensity_jitter: 2.0,
                ..Default::default()
            },
            "intensity_jitter",
        ),
        (
            PhantomOptions {
                max_rotation_deg: Some(f64::NEG_INFINITY),
                ..Default::default()
            },
            "max_rotation_deg",
        ),
        (
            PhantomOptions {
                max_translation_mm: Some(1e9),
                ..Default::default()
            },
            "max_translation_mm",
        ),
        (
            PhantomOptions {
                spacing: Some([1.0, f64::NAN, 1.0]),
                ..Default::default()
            },
            "spacing",
        ),
        (
            PhantomOptions {
                spacing: Some([0.0, 1.0, 1.0]),
                ..Default::default()
            },
            "spacing",
        ),
        (
            PhantomOptions {
                spacing: Some([0.5, 0.5, 0.5]),
                ..Default::default()
            },
            "field of view",
        ),
        (
            PhantomOptions {
                context: 0.5,
                ..Default::default()
            },
            "`context`",
        ),
        (
            PhantomOptions {
                context: 5.0,
                ..Default::default()
            },
            "`context`",
        ),
        (
            PhantomOptions {
                context: f64::NAN,
                ..Default::default()
            },
            "`context`",
        ),
        (
            PhantomOptions {
                random_appearance: 1.5,
                ..Default::default()
            },
            "`random_appearance`",
        ),
        (
            PhantomOptions {
                random_appearance: -0.1,
                ..Default::default()
            },
            "`random_appearance`",
        ),
        (
            PhantomOptions {
                anatomy_variation: 0.5,
                ..Default::default()
            },
            "`anatomy_variation`",
        ),
        (
            PhantomOptions {
                anatomy_variation: 2.6,
                ..Default::default()
            },
            "`anatomy_variation`",
        ),
        (
            PhantomOptions {
                anatomy_variation: f64::NAN,
                ..Default::default()
            },
            "`anatomy_variation`",
        ),
    ];
    for organ in Organ::ALL {
        for (opts, needle) in &bad {
            match generate(organ, 1, opts) {
                Err(e) => {
                    let msg = e.to_string();
                    assert!(
                        msg.contains(needle),
                        "{organ:?}: message {msg:?} lacks {needle:?}"
                    );
                }
                Ok(_) => panic!("{organ:?}: {opts:?} was accepted"),
            }
        }
    }
    assert!(matches!(
        generate(
            Organ::Heart,
            1,
            &PhantomOptions {
                grid: Some([0, 1, 1]),
                ..Default::default()
            }
        ),
        Err(PhantomError::InvalidGrid { .. })
    ));
    // Wider anatomy is the heart's alone: the other organs name what they lack.
    let wide = PhantomOptions {
        anatomy_variation: 2.0,
        ..Default::default()
    };
    for organ in [Organ::Hippocampus, Organ::Lungs] {
        let msg = generate(organ, 1, &wide)
            .err()
            .unwrap_or_else(|| panic!("{organ:?} accepted anatomy_variation 2"))
            .to_string();
        assert!(
            msg.contains("anatomy_variation") && msg.contains("only the heart"),
            "{organ:?}: {msg}"
        );
    }
}

#[test]
fn extreme_but_valid_options_still_give_valid_phantoms() {
    // Smallest grid, no deformation, maximal rotation, MRI heart, CT hippocampus, all flips.
    let cases = [
        (
            Organ::Heart,
            PhantomOptions {
                grid: Some([24, 24, 24]),
                modality: Some(Modality::Mri),
                ..Default::default()
            },
        ),
        (
            Organ::Hippocampus,
            PhantomOptions {
                grid: Some([16, 16, 16]),
                modality: Some(Modality::Ct),
                deformation: 0.0,
                ..Default::default()
            },
        ),
        (
            Organ::Lungs,
            PhantomOptions {
                grid: Some([20, 30, 16]),
                max_rotation_deg: Some(180.0),
                flip_axes: [true; 3],
                ..Default::default()
            },
        ),
    ];
    for (organ, opts) in cases {
        let p = make(organ, 3, &opts);
        assert!(p.image.data.iter().all(|v| v.is_finite()));
        let m = measure(&p);
        assert_eq!(m.on_border, 0, "{organ:?}");
        for l in 1..=m.parts {
            assert!(m.components[l] <= 1, "{organ:?} part {l}");
        }
    }
}

/// `other_modality`: at 1 a heart case (CT by default) is the bright-blood MR of the same
/// anatomy, with the labels unchanged. The MR's tissue order is the reverse of the CT's where it
/// should be: fat is about as bright as blood and brighter than the myocardium, while in CT it
/// is darker. The lungs are darker than the myocardium in both, and the MR has no negative
/// values. At 0.5 some of 16 cases are drawn each way; at 0 no draw is made (the default
/// case's bytes).
#[test]
fn other_modality_draws_the_other_scanner_model_per_case() {
    let ct = make(Organ::Heart, 4, &PhantomOptions::default());
    let all = PhantomOptions {
        other_modality: 1.0,
        ..Default::default()
    };
    let mr = make(Organ::Heart, 4, &all);
    assert_eq!((ct.modality, mr.modality), (Modality::Ct, Modality::Mri));
    assert_eq!(
        ct.labels.data, mr.labels.data,
        "the anatomy does not change"
    );
    let of = |p: &Phantom, t: Tissue| mean_where(p, |_, x| x == t as u8);
    for (p, name) in [(&ct, "CT"), (&mr, "MR")] {
        println!(
            "{name} means: blood {:.0}, fat {:.0}, myocardium {:.0}, lung {:.0}",
            of(p, Tissue::ArterialBlood),
            of(p, Tissue::Fat),
            of(p, Tissue::Myocardium),
            of(p, Tissue::Lung)
        );
    }
    let (blood, fat, myo, lung) = (
        of(&mr, Tissue::ArterialBlood),
        of(&mr, Tissue::Fat),
        of(&mr, Tissue::Myocardium),
        of(&mr, Tissue::Lung),
    );
    assert!(
        (fat / blood - 1.0).abs() < 0.2,
        "MR: fat {fat} vs blood {blood}"
    );
    assert!(fat > myo && blood > myo && lung < myo, "MR order");
    assert!(mr.image.data.iter().all(|&v| v >= 0.0));
    let ct_myo = of(&ct, Tissue::Myocardium);
    assert!(of(&ct, Tissue::Fat) < ct_myo && of(&ct, Tissue::ArterialBlood) > ct_myo);
    let half = PhantomOptions {
        other_modality: 0.5,
        grid: Some([48; 3]),
        ..Default::default()
    };
    let mri = (0..16)
        .filter(|&s| make(Organ::Heart, s, &half).modality == Modality::Mri)
        .count();
    assert!((3..=13).contains(&mri), "{mri} of 16 cases MR");
    probability_option_is_off_at_zero_and_range_checked(
        "other_modality",
        4,
        &PhantomOptions::default(),
        |o, p| o.other_modality = p,
    );
}

/// A probability option of `PhantomOptions` (`set` writes it): at 0 no draw is made, so seed
/// `seed` keeps the bytes it has with `base`, and values outside [0, 1] are refused by name.
fn probability_option_is_off_at_zero_and_range_checked(
    name: &str,
    seed: u64,
    base: &PhantomOptions,
    set: fn(&mut PhantomOptions, f64),
) {
    let mut zero = base.clone();
    set(&mut zero, 0.0);
    assert_eq!(
        make(Organ::Heart, seed, &zero).image,
        make(Organ::Heart, seed, base).image,
        "{name} = 0"
    );
    for bad in [-0.1, 1.5, f64::NAN] {
        let mut opts = PhantomOptions::default();
        set(&mut opts, bad);
        let e = generate(Organ::Heart, 1, &opts).unwrap_err().to_string();
        assert!(e.contains(name), "{e}");
    }
}

/// `distractors`: at 1 a heart case in a body gets blobs and tubes of ordinary tissue away from
/// the heart. The labels are the same voxels as without them, the tissue changes only in the
/// background and only inside the body (never in the air around it), and nowhere within 10 mm
/// of the heart's labels; enough changes to matter (≥ 0.1 % of the field of view over 4 cases).
/// At 0 no draw is made (the default case's bytes); values outside [0, 1] are refused.
#[test]
fn distractors_change_only_background_tissue_away_from_the_organ() {
    let base = PhantomOptions {
        grid: Some([64; 3]),
        context: 3.0,
        ..Default::default()
    };
    let with = PhantomOptions {
        distractors: 1.0,
        ..base.clone()
    };
    let mut changed = 0usize;
    let mut total = 0usize;
    for seed in 0..4 {
        let plain = make(Organ::Heart, seed, &base);
        let busy = make(Organ::Heart, seed, &with);
        assert_eq!(plain.labels.data, busy.labels.data, "seed {seed}: labels");
        let dims = plain.labels.dims;
        let ijk = |i: usize| {
            [
                i % dims[0],
                (i / dims[0]) % dims[1],
                i / (dims[0] * dims[1]),
            ]
        };
        let spacing: Vec<f64> = (0..3)
            .map(|a| plain.labels.affine.col(a).truncate().length())
            .collect();
        let labelled: Vec<[usize; 3]> = (0..plain.labels.data.len())
            .filter(|&i| plain.labels.data[i] != 0)
            .map(ijk)
            .collect();
        for i in 0..plain.tissue.data.len() {
            let (a, b) = (plain.tissue.data[i], busy.tissue.data[i]);
            if a == b {
                continue;
            }
            changed += 1;
            assert_eq!(
                plain.labels.data[i], 0,
                "seed {seed}: a labelled voxel changed"
            );
            assert_ne!(a, Tissue::Air as u8, "seed {seed}: a distractor in the air");
            let v = ijk(i);
            let near = labelled.iter().any(|l| {
                (0..3)
                    .map(|k| ((v[k] as f64 - l[k] as f64) * spacing[k]).powi(2))
                    .sum::<f64>()
                    < 100.0
            });
            assert!(
                !near,
                "seed {seed}: voxel {v:?} changed within 10 mm of the heart"
            );
        }
        total += plain.tissue.data.len();
    }
    assert!(
        changed * 1000 >= total,
        "only {changed} of {total} voxels changed"
    );
    probability_option_is_off_at_zero_and_range_checked("distractors", 1, &base, |o, p| {
        o.distractors = p
    });
}

/// A slab case is the same phantom with one axis cut close to the organ: every voxel kept is
/// the full case's voxel at the same world position, every labelled voxel is kept, and the
/// cut leaves one voxel plus at most 4 mm of background on each side it cuts.
#[test]
fn a_slab_keeps_the_organ_and_cuts_one_axis_close_to_it() {
    let base = PhantomOptions {
        grid: Some([48; 3]),
        context: 2.0,
        ..Default::default()
    };
    let with = PhantomOptions {
        slab: 1.0,
        ..base.clone()
    };
    let mut axes_cut = [false; 3];
    for seed in 0..6 {
        let full = make(Organ::Heart, seed, &base);
        let cut = make(Organ::Heart, seed, &with);
        let changed: Vec<usize> = (0..3)
            .filter(|&a| cut.labels.dims[a] != full.labels.dims[a])
            .collect();
        assert_eq!(changed.len(), 1, "seed {seed}: {:?}", cut.labels.dims);
        let axis = changed[0];
        axes_cut[axis] = true;
        // The offset of the slab's first voxel in the full grid, from the two affines.
        let origin = full
            .labels
            .world_to_voxel(cut.labels.affine.w_axis.truncate());
        let offset = origin[axis].round() as usize;
        assert!((origin[axis] - offset as f64).abs() < 1e-6, "{origin}");
        assert_eq!(cut.labels.affine.x_axis, full.labels.affine.x_axis);
        assert_eq!(cut.labels.affine.z_axis, full.labels.affine.z_axis);
        let d = cut.labels.dims;
        let mut along = (usize::MAX, 0);
        for k in 0..d[2] {
            for j in 0..d[1] {
                for i in 0..d[0] {
                    let mut f = [i, j, k];
                    f[axis] += offset;
                    let [fi, fj, fk] = f;
                    assert_eq!(cut.image.get(i, j, k), full.image.get(fi, fj, fk));
                    assert_eq!(cut.tissue.get(i, j, k), full.tissue.get(fi, fj, fk));
                    assert_eq!(cut.labels.get(i, j, k), full.labels.get(fi, fj, fk));
                    if cut.labels.get(i, j, k) != 0 {
                        let v = [i, j, k][axis];
                        along = (along.0.min(v), along.1.max(v));
                    }
                }
            }
        }
        let count =
            |p: &printmesh::phantom::Phantom| p.labels.data.iter().filter(|&&l| l != 0).count();
        assert_eq!(
            count(&cut),
            count(&full),
            "seed {seed}: labelled voxels lost"
        );
        // Background left on each side: one voxel plus 0–4 mm, or what the full field had.
        let spacing = full.labels.spacing()[axis];
        let most = 1 + (4.0 / spacing) as usize;
        let before = along.0;
        let after = d[axis] - 1 - along.1;
        for (side, left, full_side) in [
            ("first", before, along.0 + offset),
            (
                "last",
                after,
                full.labels.dims[axis] - 1 - (along.1 + offset),
            ),
        ] {
            assert!(
                (1..=most).contains(&left) || left == full_side,
                "seed {seed}, axis {axis}, {side} side: {left} voxels of background (1..={most})"
            );
        }
    }
    assert!(axes_cut.iter().filter(|&&c| c).count() >= 2, "{axes_cut:?}");
    probability_option_is_off_at_zero_and_range_checked("slab", 1, &base, |o, p| o.slab = p);
}

#[test]
fn options_round_trip_through_json() {
    let opts = PhantomOptions {
        grid: Some([64, 64, 32]),
        modality: Some(Modality::Mri),
        noise: Some(5.0),
        flip_axes: [true, false, true],
        context: 2.5,
        random_appearance: 0.25,
        anatomy_variation: 2.5,
        ..Default::default()
    };
    let json = serde_json::to_string(&opts).unwrap();
    assert!(
        json.contains(r#""context":2.5"#) && json.contains(r#""random_appearance":0.25"#),
        "{json}"
    );
    let back: PhantomOptions = serde_json::from_str(&json).unwrap();
    assert_eq!(back, opts);
    let partial: PhantomOptions = serde_json::from_str(r#"{"noise": 12.0}"#).unwrap();
    assert_eq!(
        partial,
        PhantomOptions {
            noise: Some(12.0),
            ..Default::default()
        }
    );
    // Options written before `context`, `random_appearance` and `anatomy_variation` existed
    // keep their meaning.
    assert_eq!(
        (
            partial.context,
            partial.random_appearance,
            partial.anatomy_variation
        ),
        (1.0, 0.0, 1.0)
    );
}

#[test]
fn voxels_larger_than_the_organ_are_an_error() {
    // A part that vanishes is reported, not returned as a silently incomplete phantom.
    for organ in [Organ::Heart, Organ::Hippocampus] {
        let coarse = PhantomOptions {
            grid: Some([16, 16, 16]),
            spacing: Some([100.0, 100.0, 100.0]),
            ..Default::default()
        };
        let e = generate(organ, 1, &coarse).unwrap_err();
        assert!(
            matches!(e, PhantomError::TooCoarse { .. }),
            "{organ:?}: {e}"
        );
        assert!(e.to_string().contains("too coarse"), "{e}");
    }
}

/// Voxel index ranges (first, last) of the labelled voxels per axis.
fn label_box(p: &Phantom) -> [(usize, usize); 3] {
    let [nx, ny, _] = p.labels.dims;
    let mut b = [(usize::MAX, 0usize); 3];
    for (idx, &l) in p.labels.data.iter().enumerate() {
        if l == 0 {
            continue;
        }
        let ijk = [idx % nx, (idx / nx) % ny, idx / (nx * ny)];
        for a in 0..3 {
            b[a] = (b[a].0.min(ijk[a]), b[a].1.max(ijk[a]));
        }
    }
    b
}

/// Mean over the axes of the fraction of the field of view the labels' bounding box spans.
fn label_fill(p: &Phantom) -> f64 {
    let b = label_box(p);
    (0..3)
        .map(|a| (b[a].1 - b[a].0 + 1) as f64 / p.labels.dims[a] as f64)
        .sum::<f64>()
        / 3.0
}

fn tissue_at(p: &Phantom, i: usize, j: usize, k: usize) -> Tissue {
    Tissue::from_u8(p.tissue.get(i, j, k)).expect("valid tissue code")
}

/// How many of the 8 corner voxels of the grid are air.
fn air_corners(p: &Phantom) -> usize {
    let [nx, ny, nz] = p.labels.dims;
    (0..8)
        .filter(|c| {
            let (i, j, k) = (
                if c & 1 == 0 { 0 } else { nx - 1 },
                if c & 2 == 0 { 0 } else { ny - 1 },
                if c & 4 == 0 { 0 } else { nz - 1 },
            );
            tissue_at(p, i, j, k) == Tissue::Air
        })
        .count()
}

/// Tissues met (runs merged) walking along x at the labels' centroid row, from a grid end
/// that is air to the first labelled voxel; `None` if neither end of the row is air.
fn walk_in_from_air(p: &Phantom) -> Option<Vec<Tissue>> {
    let [nx, ny, _] = p.labels.dims;
    let (mut s, mut n) = ([0usize; 3], 0usize);
    for (idx, &l) in p.labels.data.iter().enumerate() {
        if l != 0 {
            s[0] += idx % nx;
            s[1] += (idx / nx) % ny;
            s[2] += idx / (nx * ny);
            n += 1;
        }
    }
    let (j, k) = (s[1] / n, s[2] / n);
    let from_low = tissue_at(p, 0, j, k) == Tissue::Air;
    let from_high = tissue_at(p, nx - 1, j, k) == Tissue::Air;
    let order: Vec<usize> = if from_low {
        (0..nx).collect()
    } else if from_high {
        (0..nx).rev().collect()
    } else {
        return None;
    };
    let mut seq: Vec<Tissue> = Vec::new();
    for i in order {
        if p.labels.get(i, j, k) != 0 {
            return Some(seq);
        }
        let t = tissue_at(p, i, j, k);
        if seq.last() != Some(&t) {
            seq.push(t);
        }
    }
    panic!("the row through the labels' centroid holds no label");
}

/// Axial slices holding two bone voxels more than `mm` apart in-plane: the heart phantom's only
/// bone without context is its spine, a vertical cylinder 40 mm across, so such a slice shows
/// a rib or the sternum.
fn slices_with_bone_apart(p: &Phantom, mm: f64) -> usize {
    let [nx, ny, nz] = p.labels.dims;
    let sp = p.labels.spacing();
    (0..nz)
        .filter(|&k| {
            let bone: Vec<(f64, f64)> = (0..nx * ny)
                .filter(|&ij| tissue_at(p, ij % nx, ij / nx, k) == Tissue::Bone)
                .map(|ij| ((ij % nx) as f64 * sp.x, (ij / nx) as f64 * sp.y))
                .collect();
            bone.iter().any(|a| {
                bone.iter()
                    .any(|b| (a.0 - b.0) * (a.0 - b.0) + (a.1 - b.1) * (a.1 - b.1) > mm * mm)
            })
        })
        .count()
}

#[test]
fn context_shows_the_heart_in_a_torso() {
    // The random field of view: the organ fills clearly less of it, and stays whole.
    let (mut fill_1, mut fill_ctx) = (0.0, 0.0);
    for seed in 0..4 {
        let grid = Some([96, 96, 96]);
        let base = make(
            Organ::Heart,
            seed,
            &PhantomOptions {
                grid,
                ..Default::default()
            },
        );
        let p = make(
            Organ::Heart,
            seed,
            &PhantomOptions {
                grid,
                context: 2.5,
                ..Default::default()
            },
        );
        let what = format!("heart seed {seed} context 2.5");
        let m = measure(&p);
        check_common(&p, &m, &what);
        let (a, b) = (label_fill(&base), label_fill(&p));
        let sp = p.labels.spacing();
        println!(
            "{what}: labels span {:.0} % of the field of view per axis ({:.0} % without context), spacing [{:.2} {:.2} {:.2}] mm, {} air corners",
            100.0 * b,
            100.0 * a,
            sp.x,
            sp.y,
            sp.z,
            air_corners(&p)
        );
        fill_1 += a / 4.0;
        fill_ctx += b / 4.0;
        // Without context the chest goes on to the edges: no air, no rib.
        assert!(!base.tissue.data.contains(&(Tissue::Air as u8)), "{what}");
        assert_eq!(slices_with_bone_apart(&base, 100.0), 0, "{what}");
    }
    assert!(
        fill_ctx < 0.6 && fill_ctx < 0.75 * fill_1,
        "labels span {fill_ctx:.2} of the field of view with context, {fill_1:.2} without"
    );

    // A field of view larger than any torso (432 mm): at most one corner of each axial end can
    // lie inside the body, and a row through the heart meets skin fat, then muscle.
    for seed in 0..4 {
        let p = make(
            Organ::Heart,
            seed,
            &PhantomOptions {
                grid: Some([96, 96, 96]),
                spacing: Some([4.5, 4.5, 4.5]),
                context: 2.5,
                ..Default::default()
            },
        );
        let what = format!("heart seed {seed} in 432 mm");
        let m = measure(&p);
        check_common(&p, &m, &what);
        let corners = air_corners(&p);
        assert!(corners >= 6, "{what}: {corners} air corners");
        let seq = walk_in_from_air(&p).unwrap_or_else(|| panic!("{what}: no air at either end"));
        println!("{what}: {corners} air corners; from the side: {seq:?}");
        assert_eq!(
            &seq[..3],
            &[Tissue::Air, Tissue::Fat, Tissue::Muscle],
            "{what}: {seq:?}"
        );
        assert!(
            seq.contains(&Tissue::Lung),
            "{what}: no lung beside the heart"
        );
        let ribs = slices_with_bone_apart(&p, 100.0);
        let bone = p
            .tissue
            .data
            .iter()
            .filter(|&&t| t == Tissue::Bone as u8)
            .count();
        let marrow = p
            .tissue
            .data
            .iter()
            .filter(|&&t| t == Tissue::Marrow as u8)
            .count();
        println!("{what}: {ribs} slices with ribs, {bone} bone and {marrow} marrow voxels");
        assert!(
            ribs >= 10,
            "{what}: {ribs} slices with bone beyond the spine"
        );
    }
}

#[test]
fn context_shows_the_hippocampus_in_a_head() {
    for seed in 0..4 {
        // 256 mm per axis: more than any head, so at most one grid corner lies in it.
        let p = make(
            Organ::Hippocampus,
            seed,
            &PhantomOptions {
                grid: Some([64, 64, 64]),
                spacing: Some([4.0, 4.0, 4.0]),
                context: 2.0,
                ..Default::default()
            },
        );
        let what = format!("hippocampus seed {seed} in 256 mm");
        let m = measure(&p);
        check_common(&p, &m, &what);
        let count = |t: Tissue| p.tissue.data.iter().filter(|&&x| x == t as u8).count();
        let (air, bone) = (count(Tissue::Air), count(Tissue::Bone));
        let corners = air_corners(&p);
        println!(
            "{what}: {corners} air corners, {air} air, {bone} bone, {} white matter voxels",
            count(Tissue::WhiteMatter)
        );
        assert!(corners >= 7, "{what}: {corners} air corners");
        // A skull: a shell 5–8 mm thick (bone tables round the diploe) about a brain ~150 ×
        // 180 × 130 mm covers thousands of 4 mm voxels; the organ lies anywhere in the field
        // of view, so part of the head may lie outside it.
        assert!(bone > 500, "{what}: {bone} bone voxels");
        // The head is ~2 L of the 16.8 L field of view.
        assert!(air > p.tissue.len() / 2, "{what}: {air} air voxels");
        assert!(
            count(Tissue::WhiteMatter) > 3000,
            "{what}: too little brain"
        );
        // From the air beside the head to the hippocampus: scalp, then the skull.
        let seq = walk_in_from_air(&p).unwrap_or_else(|| panic!("{what}: no air at either end"));
        println!("{what}: from the side: {seq:?}");
        let skull = seq
            .iter()
            .position(|&t| t == Tissue::Bone)
            .unwrap_or_else(|| panic!("{what}: no skull on the way in: {seq:?}"));
        assert_eq!(seq[0], Tissue::Air, "{what}");
        assert!(
            seq[1..skull]
                .iter()
                .all(|t| [Tissue::Fat, Tissue::Muscle].contains(t)),
            "{what}: {seq:?}"
        );
        assert!(
            seq[skull..]
                .iter()
                .any(|t| [Tissue::GreyMatter, Tissue::WhiteMatter].contains(t)),
            "{what}: no brain inside the skull: {seq:?}"
        );
    }
}

#[test]
fn context_does_not_change_the_labels() {
    // Same seed and spacing, a larger grid with context: the parts are the same shapes in the
    // same world place, only sampled on another lattice (and the organ elsewhere in the grid).
    for (organ, spacing, grid) in [
        (Organ::Heart, [2.2, 2.2, 3.0], [96, 96, 96]),
        (Organ::Hippocampus, [1.2, 1.2, 1.5], [48, 48, 48]),
    ] {
        let base = make(
            organ,
            2,
            &PhantomOptions {
                grid: Some(grid),
                spacing: Some(spacing),
                ..Default::default()
            },
        );
        let wide = make(
            organ,
            2,
            &PhantomOptions {
                grid: Some(grid.map(|n| n * 2)),
                spacing: Some(spacing),
                context: 3.0,
                ..Default::default()
            },
        );
        let (a, b) = (measure(&base), measure(&wide));
        check_common(&wide, &b, &format!("{organ:?} with context"));
        let moved = (0..3)
            .map(|ax| (label_box(&base)[ax].0 as f64 - label_box(&wide)[ax].0 as f64).abs())
            .sum::<f64>();
        assert!(moved > 3.0, "{organ:?}: the organ did not move in the grid");
        for l in 1..=a.parts {
            let d = a.centroid[l].distance(b.centroid[l]);
            let r = a.ml(l) / b.ml(l);
            println!("{organ:?} part {l}: centroid moved {d:.2} mm, volume ratio {r:.3}");
            assert!(
                d < 1.0 && (r - 1.0).abs() < 0.05,
                "{organ:?} part {l}: centroid moved {d:.2} mm, volume ratio {r:.3}"
            );
        }
        // Labelled voxels keep the organ's own tissue classes in the same proportions.
        for t in [
            Tissue::Myocardium,
            Tissue::ArterialBlood,
            Tissue::GreyMatter,
        ] {
            let n = |p: &Phantom| {
                (0..p.labels.len())
                    .filter(|&i| p.labels.data[i] != 0 && p.tissue.data[i] == t as u8)
                    .count() as f64
                    * p.labels.spacing().element_product()
            };
            let (x, y) = (n(&base), n(&wide));
            assert!(
                (x - y).abs() <= 0.05 * x.max(y),
                "{organ:?}: {} {x:.0} vs {y:.0} mm³ in the labels",
                t.name()
            );
        }
    }
    // Lungs: their own chest wall and body outline, now with air beside them.
    let p = make(
        Organ::Lungs,
        1,
        &PhantomOptions {
            grid: Some([64, 64, 64]),
            context: 2.0,
            ..Default::default()
        },
    );
    check_common(&p, &measure(&p), "lungs with context");
    assert!(p.tissue.data.contains(&(Tissue::Air as u8)));
}

/// Mean image value of each tissue holding at least 200 voxels: (tissue, mean).
fn tissue_means(p: &Phantom) -> Vec<(Tissue, f64)> {
    Tissue::ALL
        .iter()
        .filter_map(|&t| {
            let v: Vec<f64> = (0..p.image.len())
                .filter(|&i| p.tissue.data[i] == t as u8)
                .map(|i| p.image.data[i] as f64)
                .collect();
            (v.len() >= 200).then(|| (t, mean(&v)))
        })
        .collect()
}

/// The tissues sorted by their mean intensity.
fn rank(means: &[(Tissue, f64)]) -> Vec<Tissue> {
    let mut m = means.to_vec();
    m.sort_by(|a, b| a.1.total_cmp(&b.1));
    m.into_iter().map(|(t, _)| t).collect()
}

#[test]
fn random_appearance_draws_new_contrasts_on_the_same_anatomy() {
    for organ in [Organ::Heart, Organ::Hippocampus] {
        let grid = Some([40, 40, 40]);
        let random = PhantomOptions {
            grid,
            random_appearance: 1.0,
            ..Default::default()
        };
        let nominal = PhantomOptions {
            grid,
            ..Default::default()
        };
        let mut orders = Vec::new();
        for seed in [3, 4] {
            let (r, n) = (make(organ, seed, &random), make(organ, seed, &nominal));
            let what = format!("{organ:?} seed {seed}");
            assert!(r.random_appearance && !n.random_appearance, "{what}");
            assert_eq!(r.labels, n.labels, "{what}: labels changed");
            assert_eq!(r.tissue, n.tissue, "{what}: tissues changed");
            assert_eq!(r.image.affine, n.image.affine, "{what}");
            let lo = r.image.data.iter().cloned().fold(f32::INFINITY, f32::min);
            let hi = r
                .image
                .data
                .iter()
                .cloned()
                .fold(f32::NEG_INFINITY, f32::max);
            assert_eq!((lo, hi), (0.0, 1000.0), "{what}: range");
            let means = tissue_means(&r);
            let nominal_order: Vec<Tissue> = rank(
                &means
                    .iter()
                    .map(|&(t, _)| (t, t.nominal(n.modality)))
                    .collect::<Vec<_>>(),
            );
            println!(
                "{what}: random means {:?}",
                means
                    .iter()
                    .map(|(t, m)| format!("{} {m:.0}", t.name()))
                    .collect::<Vec<_>>()
            );
            assert!(means.len() >= 3, "{what}: {means:?}");
            // Tissues brighter or darker than the modality's table says.
            assert_ne!(
                rank(&means),
                nominal_order,
                "{what}: the nominal contrast order"
            );
            orders.push((rank(&means), means));
        }
        assert_ne!(
            orders[0].0, orders[1].0,
            "{organ:?}: two seeds, one contrast order"
        );
        let diff = orders[0]
            .1
            .iter()
            .filter_map(|(t, a)| {
                let b = orders[1].1.iter().find(|(u, _)| u == t)?.1;
                Some((a - b).abs())
            })
            .fold(0.0, f64::max);
        assert!(diff > 100.0, "{organ:?}: means differ by at most {diff:.0}");
    }

    // With probability 0.5, about half the cases are random; the others are the scanner image
    // of today, bit for bit.
    let grid = Some([24, 24, 24]);
    let mut random_cases = 0;
    for seed in 0..24 {
        let half = make(
            Organ::Hippocampus,
            seed,
            &PhantomOptions {
                grid,
                random_appearance: 0.5,
                ..Default::default()
            },
        );
        let plain = make(
            Organ::Hippocampus,
            seed,
            &PhantomOptions {
                grid,
                ..Default::default()
            },
        );
        assert_eq!(half.labels, plain.labels);
        if half.random_appearance {
            random_cases += 1;
            assert_ne!(half.image, plain.image, "seed {seed}");
        } else {
            assert!(half == plain, "seed {seed}: not today's image");
        }
    }
    assert!(
        (5..=19).contains(&random_cases),
        "{random_cases} of 24 random at p = 0.5"
    );
}
