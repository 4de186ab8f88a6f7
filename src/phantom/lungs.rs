//! Lung phantom: two lungs in a chest CT. Each lung is a dome-topped elliptic column (apex
//! ~2–3 cm above the first rib level, base on a diaphragm dome that is higher on the right over
//! the liver), hollowed medially by the mediastinum (heart, aorta, spine, great vessels). The
//! right lung is larger; the heart's left-sided bulk carves the left lung's cardiac notch.
//!
//! Lobes (labels follow the template: 1 LR, 2 MR, 3 UR, 4 LL, 5 UL):
//! - Right: an oblique fissure (a plane from T4–T5 level posteriorly down to the anterior
//!   diaphragm) puts the lower lobe posterior-inferior; anterior-superior to it, a horizontal
//!   fissure at about the 4th costal cartilage separates the upper lobe (above) from the middle
//!   lobe (below, anterior). So LR|MR, LR|UR and MR|UR all touch, and the three fissures meet
//!   along the line where the horizontal plane meets the oblique one.
//! - Left: one oblique fissure, lower lobe posterior-inferior, upper lobe (with the lingula)
//!   anterior-superior.
//! - The lungs never touch: each keeps a medial distance ≥ 9 mm from the midline, and the
//!   mediastinal structures lie between them.
//!
//! CT context: lung parenchyma ~ −850 HU with random pulmonary vessel trees (an artery and a
//! vein per lobe, 5 generations of branching), fissures visible
//! as faint pleural lines, mediastinal fat, ribs (~700 HU) in an intercostal muscle shell,
//! spine, sternum, subcutaneous fat, air outside the body, liver and a gastric air bubble below
//! the diaphragm.

use glam::{DMat3, DVec3};

use super::image::{Modality, Tissue};
use super::shape::{Aabb, Capsule, CapsuleSet, Ellipsoid, Rng, rotation};
use super::{Grid, OrganModel, Spec};

pub(crate) const SPEC: Spec = Spec {
    grid: [96, 96, 96],
    modality: Modality::Ct,
    deform_step: 70.0,
    deform_sigma: 4.0,
    slice_ratio: (1.0, 1.5),
    max_rotation_deg: 5.0,
    max_translation_mm: 15.0,
    margin_mm: 6.0,
};

const LR: u16 = 1;
const MR: u16 = 2;
const UR: u16 = 3;
const LL: u16 = 4;
const UL: u16 = 5;

/// One lung's shape (mm). `side` is +1 for the right lung (RAS +x), −1 for the left.
struct Lung {
    side: f64,
    xi_c: f64,
    a0: f64,
    b0: f64,
    yc: f64,
    z1: f64,
    apex_h: f64,
    dome_top: f64,
    dome_depth: f64,
    dome_xi: f64,
    dome_y: f64,
    z_bottom: f64,
    medial: f64,
    /// Oblique fissure: n·(p − p0) < 0 is the lower lobe.
    oblique: (DVec3, DVec3),
    /// Horizontal fissure (right only): z < z0 + slope·y is the middle lobe.
    horizontal: Option<(f64, f64)>,
}

impl Lung {
    fn inside(&self, q: DVec3) -> bool {
        let xi = self.side * q.x;
        if xi < self.medial || q.z < self.z_bottom {
            return false;
        }
        let scale = if q.z <= self.z1 {
            1.0
        } else {
            let t = (q.z - self.z1) / self.apex_h;
            if t >= 1.0 {
                return false;
            }
            (1.0 - t * t).sqrt()
        };
        let dx = (xi - self.xi_c) / (self.a0 * scale);
        let dy = (q.y - self.yc) / (self.b0 * scale);
        if dx * dx + dy * dy > 1.0 {
            return false;
        }
        let ex = (xi - self.dome_xi) / self.a0;
        let ey = (q.y - self.dome_y) / self.b0;
        q.z >= self.dome_top - self.dome_depth * (ex * ex + ey * ey)
    }

    fn lobe(&self, q: DVec3) -> u16 {
        let lower = self.oblique.1.dot(q - self.oblique.0) < 0.0;
        match (self.horizontal, lower) {
            (Some(_), true) => LR,
            (Some((z0, slope)), false) => {
                if q.z < z0 + slope * q.y {
                    MR
                } else {
                    UR
                }
            }
            (None, true) => LL,
            (None, false) => UL,
        }
    }

    fn aabb(&self) -> Aabb {
        let (lo, hi) = (self.xi_c - self.a0, self.xi_c + self.a0);
        let (x0, x1) = if self.side > 0.0 {
            (lo, hi)
        } else {
            (-hi, -lo)
        };
        Aabb {
            min: DVec3::new(x0, self.yc - self.b0, self.z_bottom),
            max: DVec3::new(x1, self.yc + self.b0, self.z1 + self.apex_h),
        }
    }
}

/// One sampled chest (mm, patient axes, origin near the carina).
pub struct Lungs {
    right: Lung,
    left: Lung,
    heart: Ellipsoid,
    great_vessels: Ellipsoid,
    /// Vertical cylinders (x, y, radius): spine, descending aorta.
    spine: (f64, f64, f64),
    aorta: (f64, f64, f64),
    trachea: (f64, f64, f64),
    bronchi: [Capsule; 2],
    stomach_gas: Ellipsoid,
    vessels: CapsuleSet,
    /// Inner chest wall (half axes) and body outline (half axes).
    wall: (f64, f64),
    body: (f64, f64),
    rib_period: f64,
    rib_phase: f64,
    bounds: Aabb,
}

impl Lungs {
    pub fn sample(rng: &mut Rng) -> Self {
        let g = rng.range(0.88, 1.12);
        let mut lung = |side: f64| {
            let right = side > 0.0;
            let (xi_c, a0) = if right { (74.0, 60.0) } else { (73.0, 56.0) };
            let dome_top = if right { -62.0 } else { -78.0 } * g + rng.around(0.0, 6.0);
            // Oblique fissure through a posterior point high up and an anterior point at the
            // diaphragm; the left one is a little steeper.
            let (post_z, ant_y, ant_z) = if right {
                (55.0, 80.0, -105.0)
            } else {
                (55.0, 68.0, -112.0)
            };
            let p_post = DVec3::new(0.0, -95.0, post_z + rng.around(0.0, 8.0)) * g;
            let p_ant = DVec3::new(0.0, ant_y + rng.around(0.0, 8.0), ant_z) * g;
            let along = p_ant - p_post;
            let n = DVec3::new(side * rng.around(0.0, 0.12), -along.z, along.y).normalize();
            Lung {
                side,
                xi_c: xi_c * g,
                a0: a0 * g * rng.range(0.95, 1.05),
                b0: 88.0 * g * rng.range(0.95, 1.05),
                yc: -8.0 * g,
                z1: 10.0 * g,
                apex_h: 100.0 * g * rng.range(0.95, 1.05),
                dome_top,
                dome_depth: 55.0 * g,
                dome_xi: 62.0 * g,
                dome_y: 12.0 * g,
                z_bottom: -150.0 * g,
                medial: if right { 9.0 } else { 11.0 } * g,
                oblique: (p_post, n),
                horizontal: right.then(|| (rng.around(-16.0, 6.0) * g, rng.around(0.0, 0.08))),
            }
        };
        let right = lung(1.0);
        let left = lung(-1.0);

        let heart = Ellipsoid::new(
            DVec3::new(-22.0, 28.0, -58.0) * g,
            DVec3::new(66.0, 52.0, 52.0) * g * rng.range(0.92, 1.08),
        );
        let great_vessels = Ellipsoid::new(
            DVec3::new(0.0, 5.0, 20.0) * g,
            DVec3::new(30.0, 42.0, 45.0) * g,
        );
        let spine = (0.0, -96.0 * g, 24.0 * g);
        let aorta = (-24.0 * g, -70.0 * g, 14.0 * g);
        let trachea = (0.0, -28.0 * g, 9.0 * g);
        let carina = DVec3::new(0.0, -28.0, -5.0) * g;
        let bronchi = [
            Capsule::new(carina, DVec3::new(45.0, -24.0, -22.0) * g, 7.0 * g),
            Capsule::new(carina, DVec3::new(-45.0, -24.0, -30.0) * g, 6.5 * g),
        ];
        let stomach_gas = Ellipsoid::new(
            DVec3::new(-60.0 * g, 10.0 * g, left.dome_top - 28.0 * g),
            DVec3::new(32.0, 26.0, 16.0) * g,
        );

        // Pulmonary vessel tree: trunks from each hilum towards each lobe, branching 3 times.
        let mut caps = Vec::new();
        let targets: [(f64, DVec3); 5] = [
            (1.0, DVec3::new(78.0, -10.0, 60.0)),
            (1.0, DVec3::new(72.0, 50.0, -35.0)),
            (1.0, DVec3::new(78.0, -45.0, -70.0)),
            (-1.0, DVec3::new(72.0, 10.0, 45.0)),
            (-1.0, DVec3::new(72.0, -45.0, -75.0)),
        ];
        for (side, target) in targets {
            // An artery and a vein per lobe, leaving the hilum a little apart.
            for offset in [DVec3::new(0.0, -6.0, 6.0), DVec3::new(0.0, 8.0, -8.0)] {
                let hilum = (DVec3::new(side * 42.0, -18.0, -12.0) + offset) * g;
                let target = DVec3::new(side * target.x, target.y, target.z) * g;
                let d = target - hilum;
                branch(
                    rng,
                    &mut caps,
                    hilum,
                    d.normalize(),
                    d.length() * 0.35,
                    7.0 * g,
                    5,
                );
            }
        }
        let vessels = CapsuleSet::new(caps, 20.0);

        let bounds = right.aabb().union(left.aabb());
        Self {
            right,
            left,
            heart,
            great_vessels,
            spine,
            aorta,
            trachea,
            bronchi,
            stomach_gas,
            vessels,
            wall: (142.0 * g, 100.0 * g),
            body: (172.0 * g, 128.0 * g),
            rib_period: 26.0 * g,
            rib_phase: rng.range(0.0, 1.0),
            bounds,
        }
    }

    fn mediastinal(&self, q: DVec3, grow: f64) -> bool {
        let cyl = |c: (f64, f64, f64)| {
            let (dx, dy) = (q.x - c.0, q.y - c.1);
            let r = c.2 + grow;
            dx * dx + dy * dy <= r * r
        };
        self.heart.grown(grow).contains(q)
            || self.great_vessels.grown(grow).contains(q)
            || cyl(self.spine)
            || cyl(self.aorta)
    }

    fn context(&self, q: DVec3) -> Tissue {
        let (wx, wy) = self.wall;
        let rho = ((q.x / wx) * (q.x / wx) + (q.y / wy) * (q.y / wy)).sqrt();
        let mean_r = 0.5 * (wx + wy);
        let depth = (rho - 1.0) * mean_r;
        let (bx, by) = self.body;
        let rho_body = ((q.x / bx) * (q.x / bx) + (q.y / by) * (q.y / by)).sqrt();
        if rho_body > 1.0 {
            return Tissue::Air;
        }
        let cyl = |c: (f64, f64, f64)| {
            let (dx, dy) = (q.x - c.0, q.y - c.1);
            (dx * dx + dy * dy).sqrt() - c.2
        };
        // Spine: vertebral bodies with discs, canal behind.
        let sd = cyl(self.spine);
        if sd <= 0.0 {
            let disc = (q.z / (self.rib_period * 1.15)).rem_euclid(1.0) < 0.2;
            return if disc {
                Tissue::Muscle
            } else if sd > -3.0 {
                Tissue::Bone
            } else {
                Tissue::Marrow
            };
        }
        let canal = (self.spine.0, self.spine.1 - self.spine.2 - 10.0, 8.0);
        let cd = cyl(canal);
        if cd <= 0.0 {
            return Tissue::Csf;
        }
        if cd <= 5.0 {
            return Tissue::Bone;
        }
        let below_diaphragm =
            q.z < self.right.dome_top.max(self.left.dome_top) + 10.0 && rho < 1.0 && {
                let lung = if q.x > 0.0 { &self.right } else { &self.left };
                let xi = lung.side * q.x;
                let ex = (xi - lung.dome_xi) / lung.a0;
                let ey = (q.y - lung.dome_y) / lung.b0;
                q.z < lung.dome_top - lung.dome_depth * (ex * ex + ey * ey) - 6.0
            };
        if rho < 1.0 {
            if below_diaphragm && !self.heart.contains(q) {
                if self.stomach_gas.contains(q) {
                    return Tissue::Air;
                }
                return if q.x > -15.0 {
                    Tissue::Liver
                } else {
                    Tissue::Muscle
                };
            }
            if q.z > -5.0 && cyl(self.trachea) <= 0.0 || self.bronchi.iter().any(|b| b.contains(q))
            {
                return Tissue::Air;
            }
            if self.heart.contains(q) || cyl(self.aorta) <= 0.0 || self.great_vessels.contains(q) {
                return Tissue::Muscle;
            }
            return Tissue::Fat;
        }
        // Sternum anteriorly in the wall.
        let (sx, sy) = (q.x / 20.0, (q.y - wy - 6.0) / 8.0);
        if sx * sx + sy * sy <= 1.0 && q.z > -120.0 {
            return if sx * sx + sy * sy > 0.6 {
                Tissue::Bone
            } else {
                Tissue::Marrow
            };
        }
        // Ribs descend anteriorly; intercostal muscle between them.
        if depth < 12.0 && q.z > -150.0 && q.z < 115.0 {
            let band = ((q.z + 0.45 * q.y) / self.rib_period + self.rib_phase).rem_euclid(1.0);
            return if band < 0.38 {
                Tissue::Bone
            } else {
                Tissue::Muscle
            };
        }
        if rho_body > 0.9 {
            Tissue::Fat
        } else {
            Tissue::Muscle
        }
    }
}

/// Appends a vessel segment and, `depth` more levels down, two children turned 20–40° away.
fn branch(
    rng: &mut Rng,
    caps: &mut Vec<Capsule>,
    start: DVec3,
    dir: DVec3,
    len: f64,
    r: f64,
    depth: u32,
) {
    let end = start + dir * len;
    caps.push(Capsule::new(start, end, r));
    if depth == 0 {
        return;
    }
    for _ in 0..2 {
        let mut axis = dir.cross(rng.direction());
        if axis.length() < 1e-3 {
            axis = dir.any_orthonormal_vector();
        }
        let turn = rotation(
            axis.normalize(),
            super::shape::dmath::radians(rng.range(20.0, 40.0)),
        );
        let child_len = len * rng.range(0.65, 0.85);
        branch(
            rng,
            caps,
            end,
            turn * dir,
            child_len,
            (r * 0.75).max(2.0),
            depth - 1,
        );
    }
}

impl OrganModel for Lungs {
    fn bounds(&self) -> Aabb {
        self.bounds
    }

    fn orientation(&self) -> DMat3 {
        DMat3::IDENTITY
    }

    fn classify(&self, q: DVec3, _w: DVec3) -> (u16, Tissue) {
        let lung = if q.x > 0.0 { &self.right } else { &self.left };
        if lung.inside(q) && !self.mediastinal(q, 3.0) {
            let t = if self.vessels.contains(q) {
                Tissue::LungVessel
            } else {
                Tissue::Lung
            };
            return (lung.lobe(q), t);
        }
        (0, self.context(q))
    }

    /// Marks fissures: a lobe voxel face-adjacent to another lobe of the same lung shows the
    /// visceral pleura (only the lower-numbered side, so the line is one voxel thick).
    fn finish(&self, grid: &Grid, labels: &mut [u16], tissue: &mut [u8]) -> usize {
        for v in 0..labels.len() {
            let l = labels[v];
            if l != 0 && grid.face_neighbours(v).any(|n| labels[n] > l) {
                tissue[v] = Tissue::Pleura as u8;
            }
        }
        0
    }
}
