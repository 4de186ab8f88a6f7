//! Body outlines: the torso around the heart and the head around the hippocampus, drawn when
//! `PhantomOptions::context` > 1 makes the field of view larger than the organ.
//!
//! Why a module of its own: a real scan shows the organ inside a body — skin, subcutaneous fat,
//! muscle, ribs or skull — with air around it, and a network trained on an organ in endless
//! surroundings has never seen where a body ends. The organ models only describe their
//! neighbourhood (the heart's spine, chest wall line and diaphragm; the hippocampus' temporal
//! lobe); this module closes that neighbourhood into a body. It only ever sets the tissue of
//! background voxels: labels are never touched, so the ground truth is the same shapes with or
//! without a body.
//!
//! Each outline is anchored on its organ's own surroundings so the two agree: the torso's back
//! wall lies just behind the heart phantom's spine and its front wall starts at the heart's
//! chest wall line; the head is placed so that the hippocampus lies in the medial temporal lobe.
//! The lungs phantom already draws its own chest wall, ribs, sternum, subcutaneous fat and air
//! outside the body (`lungs.rs`) and gets no second outline.
//!
//! Cost: a voxel deep inside the body is recognised with one quadratic form; layers near the
//! skin take two square roots. Layer depths are the distance to the outline along the ray from
//! its centre, not the true normal distance; for these near-round outlines the two differ by a
//! few per cent, far less than the random spread of the layer thicknesses.

use glam::DVec3;

use super::image::Tissue;
use super::shape::{Aabb, Rng};

/// What a torso needs from the organ's own surroundings (patient axes, the organ model's
/// frame, mm).
pub(crate) struct ChestAnchors {
    /// Axis (x, y) of the vertical spine cylinder: the torso's midline; the back lies behind it.
    pub spine: (f64, f64),
    /// Radius of the spine cylinder.
    pub spine_r: f64,
    /// Inner surface of the anterior chest wall (the thoracic cavity ends here at the midline).
    pub chest_wall_y: f64,
    /// Height of the diaphragm dome: the ribs are counted from it.
    pub diaphragm_z: f64,
    /// Box of the labelled organ: the thoracic cavity holds it, with lung beside it.
    pub organ: Aabb,
}

/// What a head needs from the hippocampus (its canonical frame = patient axes, mm).
pub(crate) struct HeadAnchors {
    /// Centre of the hippocampus.
    pub centre: DVec3,
    /// +1 when the midline lies at larger x (a left hippocampus), −1 otherwise.
    pub medial: f64,
    /// Balls (centre, radius) that must lie inside the brain: the hippocampus and the grey
    /// matter around it.
    pub keep_inside: Vec<(DVec3, f64)>,
}

/// An elliptic cylinder (axial cross-section an ellipse, vertical axis) with skin fat, muscle
/// and a rib cage, around a thoracic cavity whose content is the organ's own surroundings.
pub(crate) struct Torso {
    cx: f64,
    cy: f64,
    /// Semi-axes of the skin outline: left-right, antero-posterior.
    a: f64,
    b: f64,
    /// Below this normalised radius (squared) a point is deeper than every layer.
    core2: f64,
    fat: f64,
    muscle: f64,
    /// Extra muscle behind the spine (paraspinal), fading out laterally.
    back_muscle: f64,
    /// Thickness of the rib ring between the muscle and the cavity.
    ring: f64,
    ribs: RibCage,
}

/// Ribs: arcs in the ring, `period` apart, descending anteriorly by `slope` mm per mm, each a
/// cortical shell around marrow; 12 of them, the lowest two floating (posterior only); the
/// sternum at the anterior midline, costal cartilage beside it, no rib behind the spine.
struct RibCage {
    period: f64,
    slope: f64,
    phase: f64,
    /// Lowest and highest rib index (`floor` of the rib coordinate).
    lowest: f64,
    highest: f64,
    /// Semi-axes of a rib's cross-section: along z, across the ring.
    half_z: f64,
    half_r: f64,
    /// A point of a rib (quadratic form ≤ 1) deeper than this is marrow.
    marrow: f64,
    sternum_half: f64,
    cartilage: f64,
    spine_half: f64,
}

/// Distance from `(x, y)` (relative to the centre) to the ellipse `a`, `b` along the ray from
/// the centre; negative outside.
fn radial_depth(x: f64, y: f64, a: f64, b: f64) -> f64 {
    let f = (x / a) * (x / a) + (y / b) * (y / b);
    if f <= 0.0 {
        return a.min(b);
    }
    let rho = f.sqrt();
    (x * x + y * y).sqrt() * (1.0 - rho) / rho
}

impl Torso {
    /// A torso for a chest whose spine, chest wall and diaphragm are given: the skin is
    /// `fat + muscle + ring` in front of the chest wall line and that plus the paraspinal
    /// muscle behind the spine, so the antero-posterior size follows from the organ's anatomy
    /// (the heart phantom's spine lies ~150 mm behind its chest wall line, so ~130–150 mm);
    /// the left-right size is drawn (130–180 mm), at least 1.15× the antero-posterior one, and
    /// widened where the organ needs more room.
    pub fn sample(rng: &mut Rng, c: &ChestAnchors) -> Self {
        let fat = rng.range(8.0, 25.0);
        let muscle = rng.range(8.0, 15.0);
        let back_muscle = rng.range(20.0, 35.0);
        let rib = rng.range(8.0, 10.0);
        let ring = rib + 4.0;
        let period = rng.range(20.0, 28.0);
        let slope = rng.range(0.25, 0.45);
        let phase = rng.unit();
        let mut a = rng.range(130.0, 180.0);
        let sternum_half = rng.range(13.0, 18.0);

        let front = c.chest_wall_y + fat + muscle + ring;
        let back = c.spine.1 - c.spine_r - (fat + muscle + back_muscle + ring);
        let (cy, b) = ((front + back) * 0.5, (front - back) * 0.5);
        let cx = c.spine.0;
        // A chest is wider than deep.
        a = a.max(1.15 * b);
        // Widen until the organ's left and right ends, with 15 mm of lung beyond them, lie in
        // the cavity (the ring, muscle and fat are `lateral` deep at the sides).
        let lateral = fat + muscle + ring;
        let y = c.organ.centre().y - cy;
        for x in [c.organ.min.x - 15.0 - cx, c.organ.max.x + 15.0 - cx] {
            let mut grow = 0;
            while radial_depth(x, y, a, b) < lateral && grow < 100 {
                a += 2.0;
                grow += 1;
            }
        }
        // The deepest layer stack is at the back: fat, both muscles, the ring.
        let deepest = fat + muscle + back_muscle + ring;
        let core = (1.0 - deepest / a.min(b)).max(0.0);
        // Rib coordinate of the diaphragm at the centre: 6 ribs above it, 6 from it down.
        let at_diaphragm = (c.diaphragm_z / period + phase).floor();
        Self {
            cx,
            cy,
            a,
            b,
            core2: core * core,
            fat,
            muscle,
            back_muscle,
            ring,
            ribs: RibCage {
                period,
                slope,
                phase,
                lowest: at_diaphragm - 5.0,
                highest: at_diaphragm + 6.0,
                half_z: 0.5 * rib,
                half_r: 0.4 * rib,
                marrow: (1.0 - 1.5 / (0.4 * rib)) * (1.0 - 1.5 / (0.4 * rib)),
                sternum_half,
                cartilage: sternum_half + 15.0,
                spine_half: c.spine_r + 6.0,
            },
        }
    }

    /// Tissue at `p` (the frame of the anchors), where the organ's surroundings say `inner`.
    pub fn tissue(&self, p: DVec3, inner: Tissue) -> Tissue {
        let (dx, dy) = (p.x - self.cx, p.y - self.cy);
        let (ux, uy) = (dx / self.a, dy / self.b);
        let f = ux * ux + uy * uy;
        if f > 1.0 {
            return Tissue::Air;
        }
        if f < self.core2 {
            return inner;
        }
        let rho = f.sqrt();
        let r = (dx * dx + dy * dy).sqrt();
        let depth = r * (1.0 - rho) / rho;
        if depth < self.fat {
            return Tissue::Fat;
        }
        // Paraspinal muscle: thickest at the posterior midline (cos⁶ of the angle from it).
        let back = if dy < 0.0 {
            let c = -dy / r;
            let c2 = c * c;
            c2 * c2 * c2
        } else {
            0.0
        };
        let muscle = self.fat + self.muscle + self.back_muscle * back;
        if depth < muscle {
            return Tissue::Muscle;
        }
        if depth < muscle + self.ring {
            return self
                .ribs
                .tissue(p.z, dx, dy, depth - muscle - 0.5 * self.ring);
        }
        inner
    }
}

impl RibCage {
    /// Tissue in the rib ring at height `z`, offset (`dx`, `dy`) from the torso's centre and
    /// `across` mm from the ring's middle (positive towards the cavity).
    fn tissue(&self, z: f64, dx: f64, dy: f64, across: f64) -> Tissue {
        let s = (z + self.slope * dy) / self.period + self.phase;
        let n = s.floor();
        let u = across / self.half_r;
        if dy > 0.0 && dx.abs() < self.cartilage {
            // Sternum (manubrium to xiphoid: from the lowest true rib to the first), its
            // cross-section an ellipse filling the ring's middle; costal cartilage beside it.
            if dx.abs() < self.sternum_half && n >= self.lowest + 3.0 && n <= self.highest {
                let v = dx / self.sternum_half;
                let e = u * u + v * v;
                if e <= 1.0 {
                    return if e > 0.45 {
                        Tissue::Bone
                    } else {
                        Tissue::Marrow
                    };
                }
            }
            return Tissue::Muscle;
        }
        if (dy < 0.0 && dx.abs() < self.spine_half) || n < self.lowest || n > self.highest {
            return Tissue::Muscle;
        }
        // Ribs 11 and 12 float: they end before the front.
        if n < self.lowest + 2.0 && dy > 0.0 {
            return Tissue::Muscle;
        }
        let v = (s - n - 0.5) * self.period / self.half_z;
        let e = u * u + v * v;
        if e > 1.0 {
            Tissue::Muscle
        } else if e > self.marrow {
            Tissue::Bone
        } else {
            Tissue::Marrow
        }
    }
}

/// An ellipsoidal head: scalp (fat over muscle), skull (cortical tables around marrow diploe),
/// a CSF layer and the cortical grey ribbon over a brain whose content is the organ's own
/// surroundings.
pub(crate) struct Head {
    c: DVec3,
    /// Semi-axes of the skin: left-right, antero-posterior, inferior-superior.
    r: DVec3,
    core2: f64,
    scalp: f64,
    skull: f64,
    csf: f64,
    cortex: f64,
}

impl Head {
    /// An adult head (skin semi-axes ~70–80 mm left-right, 85–100 antero-posterior, 65–75
    /// inferior-superior) whose centre lies 25–30 mm medial of the hippocampus, 15–22 mm above
    /// and 2–10 mm behind it; enlarged a little if the hippocampus and the tissue around it
    /// would not fit in the brain.
    pub fn sample(rng: &mut Rng, h: &HeadAnchors) -> Self {
        let mut r = DVec3::new(
            rng.range(70.0, 80.0),
            rng.range(85.0, 100.0),
            rng.range(65.0, 75.0),
        );
        let scalp = rng.range(4.0, 8.0);
        let skull = rng.range(5.0, 8.0);
        let csf = rng.range(1.5, 3.5);
        let cortex = rng.range(2.5, 3.5);
        let offset = DVec3::new(
            h.medial * rng.range(25.0, 30.0),
            -rng.range(2.0, 10.0),
            rng.range(15.0, 22.0),
        );
        let c = h.centre + offset;
        let layers = scalp + skull + csf + cortex;
        let fits = |r: DVec3| {
            h.keep_inside.iter().all(|&(p, rad)| {
                let d = (p - c) / r;
                let f = d.dot(d);
                f < 1.0 && (p - c).length() * (1.0 - f.sqrt()) / f.sqrt().max(1e-9) >= layers + rad
            })
        };
        let mut grow = 0;
        while !fits(r) && grow < 40 {
            r *= 1.02;
            grow += 1;
        }
        let core = (1.0 - layers / r.min_element()).max(0.0);
        Self {
            c,
            r,
            core2: core * core,
            scalp,
            skull,
            csf,
            cortex,
        }
    }

    /// Tissue at `p` (the hippocampus' canonical frame), where its surroundings say `inner`.
    pub fn tissue(&self, p: DVec3, inner: Tissue) -> Tissue {
        let d = p - self.c;
        let u = d / self.r;
        let f = u.dot(u);
        if f > 1.0 {
            return Tissue::Air;
        }
        if f < self.core2 {
            return inner;
        }
        let rho = f.sqrt();
        let depth = d.length() * (1.0 - rho) / rho;
        if depth < self.scalp {
            return if depth < 0.6 * self.scalp {
                Tissue::Fat
            } else {
                Tissue::Muscle
            };
        }
        let in_skull = depth - self.scalp;
        if in_skull < self.skull {
            // Outer and inner tables (~30 % each) around the diploe.
            let t = in_skull / self.skull;
            return if (0.3..0.7).contains(&t) {
                Tissue::Marrow
            } else {
                Tissue::Bone
            };
        }
        let below = in_skull - self.skull;
        if below < self.csf {
            return Tissue::Csf;
        }
        if below < self.csf + self.cortex {
            return Tissue::GreyMatter;
        }
        inner
    }
}

/// The body around an organ: which outline, in which frame.
pub(crate) enum Body {
    /// A torso in patient axes (`w`: it does not turn with the organ, like the spine).
    Torso(Torso),
    /// A head in the organ's canonical frame (`q`: it turns with the hippocampus).
    Head(Head),
}

impl Body {
    /// Tissue of a background voxel at canonical point `q` / patient-axes point `w` (as
    /// `OrganModel::classify` gets them) where the organ's surroundings say `inner`.
    pub fn tissue(&self, q: DVec3, w: DVec3, inner: Tissue) -> Tissue {
        match self {
            Body::Torso(t) => t.tissue(w, inner),
            Body::Head(h) => h.tissue(q, inner),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn chest() -> ChestAnchors {
        ChestAnchors {
            spine: (20.0, -130.0),
            spine_r: 20.0,
            chest_wall_y: 30.0,
            diaphragm_z: -80.0,
            organ: Aabb {
                min: DVec3::new(-90.0, -60.0, -90.0),
                max: DVec3::new(60.0, 30.0, 50.0),
            },
        }
    }

    #[test]
    fn torso_layers_run_from_air_to_the_cavity() {
        for seed in 0..20 {
            let c = chest();
            let t = Torso::sample(&mut Rng::new(seed, 7), &c);
            // Spine inside near the back, chest wall line inside near the front.
            assert!(t.cy - t.b < c.spine.1 - c.spine_r - 40.0);
            assert!(t.cy + t.b > c.chest_wall_y + 20.0);
            assert!(t.a >= 130.0 && t.a < 260.0, "{}", t.a);
            // Walking in from the left at the organ's centre height: air, fat, muscle, then the
            // ring (muscle or bone), then the cavity (the organ's tissue).
            let y = c.organ.centre().y;
            let mut seq: Vec<Tissue> = Vec::new();
            let mut x = t.cx - t.a - 20.0;
            while x < c.organ.min.x {
                let s = t.tissue(DVec3::new(x, y, -40.0), Tissue::Lung);
                if seq.last() != Some(&s) {
                    seq.push(s);
                }
                x += 0.25;
            }
            assert_eq!(
                &seq[..3],
                &[Tissue::Air, Tissue::Fat, Tissue::Muscle],
                "{seq:?}"
            );
            assert_eq!(seq.last(), Some(&Tissue::Lung), "{seq:?}");
            // Deep inside: always the organ's tissue.
            assert_eq!(
                t.tissue(DVec3::new(t.cx, t.cy, 0.0), Tissue::Liver),
                Tissue::Liver
            );
        }
    }

    #[test]
    fn ribs_are_bone_around_marrow_with_gaps() {
        let c = chest();
        let t = Torso::sample(&mut Rng::new(3, 7), &c);
        // Along z through the lateral ring at its middle: bone and marrow alternate with
        // intercostal muscle, ~12 ribs in all.
        let x = t.cx - radial_line(&t);
        let mut ribs = 0;
        let mut prev = Tissue::Muscle;
        let mut z = -400.0;
        while z < 400.0 {
            let s = t.tissue(DVec3::new(x, t.cy, z), Tissue::Lung);
            if s == Tissue::Bone && prev == Tissue::Muscle {
                ribs += 1;
            }
            if s != Tissue::Bone && s != Tissue::Marrow && s != Tissue::Muscle {
                panic!("{s:?} in the rib ring at z {z}");
            }
            prev = s;
            z += 0.2;
        }
        assert_eq!(ribs, 12);
    }

    /// Distance from the centre to the middle of the rib ring on the left side (y = cy).
    fn radial_line(t: &Torso) -> f64 {
        t.a - t.fat - t.muscle - 0.5 * t.ring
    }

    #[test]
    fn head_holds_the_hippocampus_in_its_brain() {
        for seed in 0..20 {
            let h = HeadAnchors {
                centre: DVec3::ZERO,
                medial: 1.0,
                keep_inside: vec![(DVec3::new(0.0, 20.0, -8.0), 12.0), (DVec3::ZERO, 10.0)],
            };
            let head = Head::sample(&mut Rng::new(seed, 7), &h);
            let off = head.c;
            assert!(off.x > 24.0 && off.x < 31.0 && off.z > 14.0 && off.y < 0.0);
            assert_eq!(
                head.tissue(DVec3::ZERO, Tissue::WhiteMatter),
                Tissue::WhiteMatter
            );
            // From the left ear inwards: air, scalp, bone, ..., CSF, grey, the brain.
            let mut seq: Vec<Tissue> = Vec::new();
            let mut x = head.c.x - head.r.x - 5.0;
            while x < head.c.x {
                let s = head.tissue(DVec3::new(x, head.c.y, head.c.z), Tissue::WhiteMatter);
                if seq.last() != Some(&s) {
                    seq.push(s);
                }
                x += 0.1;
            }
            assert_eq!(
                seq,
                [
                    Tissue::Air,
                    Tissue::Fat,
                    Tissue::Muscle,
                    Tissue::Bone,
                    Tissue::Marrow,
                    Tissue::Bone,
                    Tissue::Csf,
                    Tissue::GreyMatter,
                    Tissue::WhiteMatter
                ]
            );
        }
    }
}
