//! Heart phantom: LV (blood pool + myocardium, as the paper merges MM-WHS 500 + 205), RV, LA,
//! RA, in a contrast-enhanced CT angiogram with the vessels and surroundings that make the
//! task realistic (aortic root and pulmonary trunk bright but labelled background, as MM-WHS
//! 820/850 are ignored; pericardial fat, lungs, spine, liver).
//!
//! Local cardiac frame (mm): Z runs from the apex to the base (the atrioventricular plane is
//! Z ≈ 0), X from the LV towards the RV, Y completes a right-handed frame (anterior-superior).
//! `orientation` turns it into patient axes: the long axis points from the base to the apex
//! leftwards, anteriorly and inferiorly (azimuth 45°, 30° below the axial plane), the RV lies
//! anterior-right of the LV, the atria above and behind the ventricles.
//!
//! Which parts touch (checked in tests/it/phantom.rs):
//! - LV|RV: the interventricular septum — the RV cavity is an ellipsoid minus the LV, so it is
//!   a crescent wrapped anteriorly-right around the LV and its inner wall *is* the LV surface.
//! - LV|LA (mitral plane) and RV|RA (tricuspid plane): the atria sit on the base plane over
//!   their ventricle's footprint.
//! - LA|RA: the atrial septum, a plane cutting the two overlapping atrial ellipsoids.
//! - LV|RA and RV|LA do NOT touch: anatomically they are kept apart by the aortic root, the
//!   central fibrous body and the atrioventricular groove fat, and the template has no such
//!   wall. The aortic root carves them apart geometrically; a final one-voxel gap (26
//!   neighbours) enforces it on the grid.

use glam::{DMat3, DVec3};

use super::body::{Body, ChestAnchors, Torso};
use super::image::{Modality, Tissue};
use super::shape::{Aabb, Capsule, Ellipsoid, Rng, frame};
use super::{Grid, OrganModel, Spec, separate};

pub(crate) const SPEC: Spec = Spec {
    grid: [96, 96, 96],
    modality: Modality::Ct,
    deform_step: 40.0,
    deform_sigma: 3.0,
    slice_ratio: (1.2, 2.0),
    max_rotation_deg: 15.0,
    max_translation_mm: 10.0,
    margin_mm: 6.0,
};

const LV: u16 = 1;
const RV: u16 = 2;
const LA: u16 = 3;
const RA: u16 = 4;

/// Radius of the spine (vertebral body) cylinder; its outer 3 mm are cortical bone.
const SPINE_R: f64 = 20.0;

/// One sampled heart (all lengths mm, local cardiac frame).
pub struct Heart {
    m: DMat3,
    /// Base (AV) plane: Z = tilt.x·X + tilt.y·Y.
    tilt: [f64; 2],
    lv_outer: Ellipsoid,
    lv_cavity: Ellipsoid,
    papillary: [Capsule; 2],
    rv: Ellipsoid,
    rv_inflow: Ellipsoid,
    rvot: Capsule,
    la: Ellipsoid,
    ra: Ellipsoid,
    /// Atrial septum: signed distance n·(p − p0), RA side positive.
    septum: (DVec3, DVec3),
    la_extra: Vec<Capsule>,
    ra_extra: Vec<Capsule>,
    aorta: Capsule,
    /// Image-only vessels (label 0): pulmonary trunk, caval and pulmonary vein continuations.
    vessels: Vec<(Capsule, Tissue)>,
    /// Thickness of the fat layer around the chambers.
    fat_mm: f64,
    bounds: Aabb,
    /// Surroundings in patient axes relative to the organ centre.
    descending_aorta: DVec3,
    spine: DVec3,
    chest_wall_y: f64,
    diaphragm_z: f64,
}

impl Heart {
    /// Draws one heart; `variation` (≥ 1, `PhantomOptions::anatomy_variation`) widens the
    /// spread of its size, pose and chamber proportions around their centres.
    pub fn sample(rng: &mut Rng, variation: f64) -> Self {
        // A draw widened around the centre of its range, and the value it has by default; at 1
        // both are the draw itself, so default cases keep their bytes.
        let widened = |rng: &mut Rng, lo: f64, hi: f64| {
            let x = rng.range(lo, hi);
            let c = 0.5 * (lo + hi);
            if variation == 1.0 {
                (x, x)
            } else {
                (c + (x - c) * variation, x)
            }
        };
        let wide = |rng: &mut Rng, lo: f64, hi: f64| widened(rng, lo, hi).0;
        let g = wide(rng, 0.92, 1.08);
        // Long axis from base to apex: leftwards, anteriorly, inferiorly (RAS +x = right).
        let elev = super::shape::dmath::radians(wide(rng, 24.0, 36.0));
        let azim = super::shape::dmath::radians(wide(rng, 39.0, 51.0));
        let (se, ce) = super::shape::dmath::sin_cos(elev);
        let (sa, ca) = super::shape::dmath::sin_cos(azim);
        let z_axis = DVec3::new(ce * sa, -ce * ca, se); // apex → base: right, posterior, superior
        let m = frame(DVec3::new(1.0, 1.0, 0.0), z_axis); // X towards the RV: right-anterior
        let mt = m.transpose();
        let (right, posterior, up) = (mt * DVec3::X, mt * -DVec3::Y, mt * DVec3::Z);
        let left = -right;
        let anterior = -posterior;

        // LV: truncated prolate ellipsoid, long axis ~8–9 cm, wall ~1 cm.
        let rx = 33.0 * g * wide(rng, 0.94, 1.06);
        let ry = rx * wide(rng, 0.95, 1.05);
        let h = 58.0 * g * wide(rng, 0.95, 1.06);
        let zc = -0.42 * h;
        let wall = rng.range(8.5, 11.5);
        let lv_outer = Ellipsoid::new(DVec3::new(0.0, 0.0, zc), DVec3::new(rx, ry, h));
        let lv_cavity = Ellipsoid::new(
            DVec3::new(0.0, 0.0, zc),
            DVec3::new(rx - wall, ry - wall, h - 0.8 * wall),
        );
        let cav_r = rx - wall;
        let cav_len = h - 0.8 * wall - zc.abs();
        let pap = |dx: f64, dy: f64| {
            let d = DVec3::new(dx, dy, 0.0).normalize();
            Capsule::new(
                d * (0.92 * cav_r) + DVec3::Z * (zc - 0.35 * cav_len),
                d * (0.55 * cav_r) + DVec3::Z * (zc + 0.2 * cav_len),
                4.5 * g,
            )
        };
        let papillary = [pap(-0.55, 0.75), pap(-0.3, -0.9)];
        let (tilt_x, tilt_y) = (widened(rng, -0.06, 0.06), widened(rng, -0.06, 0.06));
        let tilt = [tilt_x.0, tilt_y.0];

        // RV: an ellipsoid offset towards +X (and a little anterior) minus the LV = crescent;
        // a basal inflow lobe under the tricuspid valve; the outflow tract rising anteriorly.
        let rv = Ellipsoid::new(
            DVec3::new(0.6 * rx * wide(rng, 0.95, 1.05), 0.18 * rx, zc + 4.0 * g),
            DVec3::new(0.95 * rx, 1.3 * rx * wide(rng, 0.95, 1.05), 0.88 * h),
        );
        let rv_inflow = Ellipsoid::new(
            DVec3::new(1.21 * rx, -0.15 * rx, -12.0 * g),
            DVec3::new(18.0, 20.0, 16.0) * g,
        );
        let rvot = Capsule::new(
            DVec3::new(0.75 * rx, 0.75 * rx, -15.0 * g),
            DVec3::new(0.45 * rx, 0.97 * rx, 18.0 * g),
            11.0 * g,
        );

        // Atria: ellipsoids above the base, overlapping, split by the septal plane. Widened,
        // an atrium keeps the depth its default draw reaches below the base plane (it grows or
        // shrinks upwards, and follows a steeper plane), so it still sits on its valve.
        let atrium = |rng: &mut Rng, centre: DVec3, radii: DVec3| {
            let (scale, default_scale) = widened(rng, 0.93, 1.07);
            let plane = |t: [f64; 2]| t[0] * centre.x + t[1] * centre.y;
            let lift =
                plane(tilt) - plane([tilt_x.1, tilt_y.1]) + radii.z * (scale - default_scale);
            Ellipsoid::new(centre + DVec3::Z * lift, radii * scale)
        };
        let la = atrium(
            rng,
            DVec3::new(-2.0, -10.0, 16.0) * g,
            DVec3::new(28.0, 20.0, 24.0) * g,
        );
        let ra = atrium(
            rng,
            DVec3::new(38.0, -6.0, 20.0) * g,
            DVec3::new(26.0, 22.0, 28.0) * g,
        );
        let septum = (
            DVec3::new(29.0, -8.0, 0.0) * g,
            DVec3::new(1.0, 0.3, 0.5).normalize(),
        );

        // Pulmonary veins (4) and appendage on the LA; caval veins on the RA. The first
        // centimetre or two belongs to the chamber label (as in MM-WHS), the rest is image only.
        let la_r = (la.r.x + la.r.y + la.r.z) / 3.0;
        let ra_r = (ra.r.x + ra.r.y + ra.r.z) / 3.0;
        let mut la_extra = Vec::new();
        let mut vessels = Vec::new();
        for (side, vert) in [(left, 0.35), (left, -0.35), (right, 0.35), (right, -0.35)] {
            let d = (posterior + side * 0.9 + up * vert).normalize();
            let r = 6.5 * g;
            la_extra.push(Capsule::new(
                la.c + d * (0.5 * la_r),
                la.c + d * (la_r + 10.0 * g),
                r,
            ));
            vessels.push((
                Capsule::new(
                    la.c + d * (la_r + 10.0 * g),
                    la.c + d * (la_r + 40.0 * g),
                    r,
                ),
                Tissue::ArterialBlood,
            ));
        }
        let laa = (left + anterior * 0.8 + up * 0.1).normalize();
        la_extra.push(Capsule::new(
            la.c + laa * (0.5 * la_r),
            la.c + laa * (la_r + 14.0 * g),
            7.0 * g,
        ));
        let ra_extra = vec![Capsule::new(
            ra.c + up * (0.5 * ra.r.z),
            ra.c + up * (ra_r + 10.0 * g),
            10.0 * g,
        )];
        vessels.push((
            Capsule::new(
                ra.c + up * (ra_r + 10.0 * g),
                ra.c + up * (ra_r + 60.0 * g),
                10.0 * g,
            ),
            Tissue::VenousBlood,
        ));
        vessels.push((
            Capsule::new(
                ra.c - up * (0.5 * ra_r),
                ra.c - up * (ra_r + 60.0 * g),
                11.0 * g,
            ),
            Tissue::VenousBlood,
        ));

        // Aortic root between the mitral valve, the RVOT and the RA; rises up and rightwards.
        let root = DVec3::new(8.0, 14.0, -1.0) * g;
        let aorta_dir = (DVec3::Z * 0.6 + up * 0.8 + right * 0.2).normalize();
        let aorta = Capsule::new(root, root + aorta_dir * (60.0 * g), 13.0 * g);
        // Pulmonary trunk continues the RVOT, then heads posteriorly (image only).
        let pt_dir = ((rvot.b - rvot.a).normalize() + posterior * 0.6 + up * 0.3).normalize();
        vessels.push((
            Capsule::new(rvot.b, rvot.b + pt_dir * (40.0 * g), 12.0 * g),
            Tissue::VenousBlood,
        ));

        let mut bounds = [
            lv_outer.aabb(),
            rv.aabb(),
            rv_inflow.aabb(),
            rvot.aabb(),
            la.aabb(),
            ra.aabb(),
        ]
        .into_iter()
        .fold(Aabb::EMPTY, Aabb::union);
        for c in la_extra.iter().chain(&ra_extra) {
            bounds = bounds.union(c.aabb());
        }
        // The fat layer may reach past the chambers' box.
        let fat_mm = rng.range(4.0, 9.0);
        let bounds = Aabb {
            min: bounds.min - DVec3::splat(fat_mm + 2.0),
            max: bounds.max + DVec3::splat(fat_mm + 2.0),
        };

        // Surroundings, in patient axes from the canonical origin.
        let la_w = m * la.c;
        let descending_aorta = la_w + DVec3::new(-14.0, -40.0, 0.0) * g;
        let spine = la_w + DVec3::new(8.0, -70.0, 0.0) * g;
        let chest_wall_y = (m * rv.c).y + 40.0 * g;
        let diaphragm_z = (m * DVec3::new(0.0, 0.0, zc - h)).z - 4.0;

        Self {
            m,
            tilt,
            lv_outer,
            lv_cavity,
            papillary,
            rv,
            rv_inflow,
            rvot,
            la,
            ra,
            septum,
            la_extra,
            ra_extra,
            aorta,
            vessels,
            fat_mm,
            bounds,
            descending_aorta,
            spine,
            chest_wall_y,
            diaphragm_z,
        }
    }

    fn chambers(&self, q: DVec3) -> Option<(u16, Tissue)> {
        let below = q.z <= self.tilt[0] * q.x + self.tilt[1] * q.y;
        if below {
            if self.lv_outer.contains(q) {
                let blood =
                    self.lv_cavity.contains(q) && !self.papillary.iter().any(|c| c.contains(q));
                return Some((
                    LV,
                    if blood {
                        Tissue::ArterialBlood
                    } else {
                        Tissue::Myocardium
                    },
                ));
            }
            if self.rv.contains(q) || self.rv_inflow.contains(q) || self.rvot.contains(q) {
                return Some((RV, Tissue::VenousBlood));
            }
            return None;
        }
        if self.aorta.contains(q) {
            return Some((0, Tissue::ArterialBlood));
        }
        if self.rvot.contains(q) {
            return Some((RV, Tissue::VenousBlood));
        }
        let side = self.septum.1.dot(q - self.septum.0);
        let in_la = self.la.contains(q);
        let in_ra = self.ra.contains(q);
        if (in_la && side < 0.0) || (!in_ra && self.la_extra.iter().any(|c| c.contains(q))) {
            return Some((LA, Tissue::ArterialBlood));
        }
        if (in_ra && side >= 0.0) || (!in_la && self.ra_extra.iter().any(|c| c.contains(q))) {
            return Some((RA, Tissue::VenousBlood));
        }
        None
    }

    /// Epicardial and pericardial fat: a few millimetres around every chamber.
    fn in_fat(&self, q: DVec3) -> bool {
        let fat = self.fat_mm;
        self.lv_outer.grown(fat).contains(q)
            || self.rv.grown(fat + 2.0).contains(q)
            || self.rv_inflow.grown(fat + 2.0).contains(q)
            || self.la.grown(fat).contains(q)
            || self.ra.grown(fat).contains(q)
            || Capsule::new(self.aorta.a, self.aorta.b, self.aorta.r + fat).contains(q)
            || Capsule::new(self.rvot.a, self.rvot.b, self.rvot.r + fat).contains(q)
    }

    fn surroundings(&self, q: DVec3, w: DVec3) -> Tissue {
        for (c, t) in &self.vessels {
            if c.contains(q) {
                return *t;
            }
        }
        if self.aorta.contains(q) {
            return Tissue::ArterialBlood;
        }
        if self.bounds.contains(q) && self.in_fat(q) {
            let below = q.z <= self.tilt[0] * q.x + self.tilt[1] * q.y;
            // Thin free walls: ~3 mm RV myocardium, ~2 mm atrial myocardium.
            let wall = if below {
                self.rv.grown(3.0).contains(q) || self.rv_inflow.grown(3.0).contains(q)
            } else {
                self.la.grown(2.0).contains(q) || self.ra.grown(2.0).contains(q)
            };
            return if wall {
                Tissue::Myocardium
            } else {
                Tissue::Fat
            };
        }
        let dxy = |c: DVec3| {
            let d = w - c;
            d.x * d.x + d.y * d.y
        };
        if dxy(self.descending_aorta) <= 144.0 {
            return Tissue::ArterialBlood;
        }
        let s = dxy(self.spine);
        if s <= SPINE_R * SPINE_R {
            return if s >= 17.0 * 17.0 {
                Tissue::Bone
            } else {
                Tissue::Marrow
            };
        }
        if w.z < self.diaphragm_z + 0.3 * w.x {
            return if w.x > -25.0 {
                Tissue::Liver
            } else {
                Tissue::Muscle
            };
        }
        if w.y > self.chest_wall_y {
            return if w.y > self.chest_wall_y + 25.0 {
                Tissue::Fat
            } else {
                Tissue::Muscle
            };
        }
        Tissue::Lung
    }
}

impl OrganModel for Heart {
    fn bounds(&self) -> Aabb {
        self.bounds
    }

    fn orientation(&self) -> DMat3 {
        self.m
    }

    fn extent(&self, rot: &DMat3) -> Aabb {
        let e = [
            &self.lv_outer,
            &self.rv,
            &self.rv_inflow,
            &self.la,
            &self.ra,
        ]
        .into_iter()
        .fold(Aabb::EMPTY, |b, e| b.union(e.rotated_aabb(rot)));
        self.la_extra
            .iter()
            .chain(&self.ra_extra)
            .chain([&self.rvot])
            .fold(e, |b, c| b.union(c.rotated_aabb(rot)))
    }

    fn classify(&self, q: DVec3, w: DVec3) -> (u16, Tissue) {
        if self.bounds.contains(q)
            && let Some(hit) = self.chambers(q)
        {
            return hit;
        }
        (0, self.surroundings(q, w))
    }

    /// A torso whose back lies behind the spine and whose front starts at the chest wall line,
    /// with the ribs counted from the diaphragm (all in patient axes, as the surroundings).
    fn body(&self, rng: &mut Rng, extent: &Aabb) -> Option<Body> {
        Some(Body::Torso(Torso::sample(
            rng,
            &ChestAnchors {
                spine: (self.spine.x, self.spine.y),
                spine_r: SPINE_R,
                chest_wall_y: self.chest_wall_y,
                diaphragm_z: self.diaphragm_z,
                organ: *extent,
            },
        )))
    }

    fn finish(&self, grid: &Grid, labels: &mut [u16], tissue: &mut [u8]) -> usize {
        separate(grid, labels, tissue, LV, RA, Tissue::Fat)
            + separate(grid, labels, tissue, RV, LA, Tissue::Fat)
    }
}
