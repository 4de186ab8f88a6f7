//! Hippocampus phantom: a curved (banana-shaped) tube ~4 cm long along an arc in a roughly
//! sagittal plane, pitched head-down and yawed head-lateral as in the brain, with an elliptic
//! cross-section that is widest in the head (~14 × 9 mm), ~11 × 8 mm in the body and tapers in
//! the tail, which also curls medially. A plane across the long axis at 34–42 % of its length
//! splits it into anterior (head, label 1) and posterior (body + tail, label 2), as MSD Task04
//! labels it. Because the plane is normal to the arc, it passes through the arc's centre and
//! meets the centreline once, so each part is one piece and they share one flat wall.
//!
//! The surroundings give T1-weighted MRI context: white matter, the temporal horn of the
//! lateral ventricle (CSF) over the superolateral surface behind a thin alveus, the ambient
//! cistern medially, the parahippocampal gyrus below and the amygdala in front of and above the
//! head — grey matter as bright as the hippocampus, separated by only a thin band, which is
//! what makes the real task hard.

use glam::{DMat3, DVec3};

use super::body::{Body, Head, HeadAnchors};
use super::image::{Modality, Tissue};
use super::shape::{Aabb, Ellipsoid, Rng, SplineField, dmath};
use super::{OrganModel, Spec};

pub(crate) const SPEC: Spec = Spec {
    grid: [48, 48, 48],
    modality: Modality::Mri,
    deform_step: 14.0,
    deform_sigma: 1.0,
    slice_ratio: (1.0, 1.4),
    max_rotation_deg: 15.0,
    max_translation_mm: 3.0,
    margin_mm: 3.0,
};

const SEGMENTS: usize = 32;

/// Centreline sample with its cross-section frame and semi-axes.
#[derive(Clone, Copy, Debug)]
struct Node {
    p: DVec3,
    /// Medial direction (width axis).
    n: DVec3,
    /// Superior-ish direction (height axis).
    b: DVec3,
    a: f64,
    h: f64,
}

/// One sampled hippocampus (mm, patient axes centred near the origin).
pub struct Hippocampus {
    nodes: Vec<Node>,
    cut_point: DVec3,
    cut_normal: DVec3,
    amygdala: Ellipsoid,
    horn_thickness: f64,
    /// Smooth random scalar (x component) that folds the surrounding cortex: grey matter
    /// where it is high, CSF-filled sulci where it is higher still.
    texture: SplineField,
    /// The region the texture's random lattice covers; beyond it the lattice would only repeat
    /// its edge, so a body outline reflects points back into it (`classify_in_body`).
    texture_box: Aabb,
    /// +1 for a left hippocampus (the midline at larger x), −1 for a right one.
    medial: f64,
    bounds: Aabb,
}

/// Nearest cross-section of the tube to a point.
struct Near {
    f: f64,
    s: f64,
    u: f64,
    v: f64,
    a: f64,
    h: f64,
}

fn smooth(t: f64) -> f64 {
    let t = t.clamp(0.0, 1.0);
    t * t * (3.0 - 2.0 * t)
}

impl Hippocampus {
    pub fn sample(rng: &mut Rng) -> Self {
        let g = rng.range(0.9, 1.1);
        let medial = if rng.coin() { 1.0 } else { -1.0 }; // left hippocampus: medial is +x
        let radius = rng.range(28.0, 40.0) * g;
        let length = rng.range(38.0, 46.0) * g;
        let span = length / radius;
        let (th_a, th_p) = (0.3 * span, -0.7 * span);
        let (sp, cp) = dmath::sin_cos(dmath::radians(rng.around(20.0, 8.0)));
        let (sy, cy) = dmath::sin_cos(dmath::radians(rng.around(15.0, 6.0)));
        let curl = rng.range(5.0, 10.0) * g;
        // (s, width, height): head, body, tail (full widths, mm).
        let (wh, hh) = (
            14.0 * g * rng.range(0.9, 1.1),
            9.0 * g * rng.range(0.9, 1.1),
        );
        let (wb, hb) = (
            11.0 * g * rng.range(0.9, 1.1),
            8.0 * g * rng.range(0.9, 1.1),
        );
        let (wt, ht) = (5.0 * g, 4.0 * g);
        let knots = [
            (0.0, 0.8 * wh, 0.8 * hh),
            (0.15, wh, hh),
            (0.33, 0.88 * wh, 0.9 * hh),
            (0.5, wb, hb),
            (0.8, 0.75 * wb, 0.75 * hb),
            (1.0, wt, ht),
        ];
        let profile = |s: f64| {
            let mut out = (knots[0].1, knots[0].2);
            for w in knots.windows(2) {
                if s >= w[0].0 && s <= w[1].0 {
                    let t = smooth((s - w[0].0) / (w[1].0 - w[0].0));
                    out = (
                        w[0].1 + (w[1].1 - w[0].1) * t,
                        w[0].2 + (w[1].2 - w[0].2) * t,
                    );
                }
            }
            out
        };

        let pts: Vec<DVec3> = (0..=SEGMENTS)
            .map(|i| {
                let s = i as f64 / SEGMENTS as f64;
                let (st, ct) = dmath::sin_cos(th_a + (th_p - th_a) * s);
                let (x, y, z) = (medial * curl * s * s * s, radius * st, radius * (1.0 - ct));
                // Pitch: anterior end down; yaw: anterior end lateral.
                let (y, z) = (y * cp + z * sp, z * cp - y * sp);
                DVec3::new(x * cy - medial * y * sy, y * cy + medial * x * sy, z)
            })
            .collect();
        let nodes: Vec<Node> = (0..=SEGMENTS)
            .map(|i| {
                let t = (pts[(i + 1).min(SEGMENTS)] - pts[i.saturating_sub(1)]).normalize();
                let n = (DVec3::X * medial - t * (t.x * medial)).normalize();
                let mut b = t.cross(n);
                if b.z < 0.0 {
                    b = -b;
                }
                let (w, h) = profile(i as f64 / SEGMENTS as f64);
                Node {
                    p: pts[i],
                    n,
                    b,
                    a: 0.5 * w,
                    h: 0.5 * h,
                }
            })
            .collect();

        let s_cut = rng.range(0.34, 0.42) * SEGMENTS as f64;
        let i = (s_cut.floor() as usize).min(SEGMENTS - 1);
        let f = s_cut - i as f64;
        let cut_point = pts[i] + (pts[i + 1] - pts[i]) * f;
        let cut_normal = (pts[i + 1] - pts[i]).normalize();

        let head = nodes[0];
        let t0 = (pts[1] - pts[0]).normalize();
        let amygdala = Ellipsoid::new(
            head.p - t0 * (3.0 * g) + head.b * (head.h + 6.5 * g),
            DVec3::new(9.0, 8.0, 7.0) * g,
        );
        let bounds = nodes.iter().fold(Aabb::EMPTY, |bb, nd| {
            let r = DVec3::splat(nd.a.max(nd.h));
            bb.union(Aabb {
                min: nd.p - r,
                max: nd.p + r,
            })
        });
        let horn_thickness = rng.range(1.5, 4.0);
        let around = Aabb {
            min: bounds.min - DVec3::splat(45.0),
            max: bounds.max + DVec3::splat(45.0),
        };
        let texture = SplineField::random(rng, around, 5.0, 1.0);
        Self {
            nodes,
            cut_point,
            cut_normal,
            amygdala,
            horn_thickness,
            texture,
            texture_box: around,
            medial,
            bounds,
        }
    }

    fn nearest(&self, q: DVec3) -> Near {
        let mut best = Near {
            f: f64::INFINITY,
            s: 0.0,
            u: 0.0,
            v: 0.0,
            a: 1.0,
            h: 1.0,
        };
        for (i, w) in self.nodes.windows(2).enumerate() {
            let (n0, n1) = (w[0], w[1]);
            let ab = n1.p - n0.p;
            let l2 = ab.dot(ab);
            let t = if l2 > 0.0 {
                ((q - n0.p).dot(ab) / l2).clamp(0.0, 1.0)
            } else {
                0.0
            };
            let d = q - (n0.p + ab * t);
            let n = n0.n + (n1.n - n0.n) * t;
            let b = n0.b + (n1.b - n0.b) * t;
            let a = n0.a + (n1.a - n0.a) * t;
            let h = n0.h + (n1.h - n0.h) * t;
            let (u, v) = (d.dot(n), d.dot(b));
            let along = if l2 > 0.0 { d.dot(ab) / l2.sqrt() } else { 0.0 };
            let cap = a.min(h);
            let f = (u / a) * (u / a) + (v / h) * (v / h) + (along / cap) * (along / cap);
            if f < best.f {
                best = Near {
                    f,
                    s: (i as f64 + t) / SEGMENTS as f64,
                    u,
                    v,
                    a,
                    h,
                };
            }
        }
        best
    }
}

impl OrganModel for Hippocampus {
    fn bounds(&self) -> Aabb {
        self.bounds
    }

    fn orientation(&self) -> DMat3 {
        DMat3::IDENTITY
    }

    fn extent(&self, rot: &DMat3) -> Aabb {
        self.nodes.iter().fold(Aabb::EMPTY, |bb, nd| {
            let (p, r) = (*rot * nd.p, DVec3::splat(nd.a.max(nd.h)));
            bb.union(Aabb {
                min: p - r,
                max: p + r,
            })
        })
    }

    fn classify(&self, q: DVec3, _w: DVec3) -> (u16, Tissue) {
        self.classify_at(q, false)
    }

    /// As `classify`, but the cortical folding beyond its lattice mirrors the folding inside,
    /// so a whole brain is folded alike (the same inside the lattice).
    fn classify_in_body(&self, q: DVec3, _w: DVec3) -> (u16, Tissue) {
        self.classify_at(q, true)
    }

    /// A head around the hippocampus, holding it and the grey matter next to it (amygdala,
    /// parahippocampal gyrus ~7 mm below) in its brain.
    fn body(&self, rng: &mut Rng, _extent: &Aabb) -> Option<Body> {
        let mut keep_inside: Vec<(DVec3, f64)> = self
            .nodes
            .iter()
            .map(|nd| (nd.p, nd.a.max(nd.h) + 8.0))
            .collect();
        keep_inside.push((self.amygdala.c, self.amygdala.r.max_element() + 3.0));
        Some(Body::Head(Head::sample(
            rng,
            &HeadAnchors {
                centre: self.bounds.centre(),
                medial: self.medial,
                keep_inside,
            },
        )))
    }
}

impl Hippocampus {
    /// Label and tissue at canonical point `q`; `fold` reflects texture look-ups outside the
    /// texture's lattice back into it.
    fn classify_at(&self, q: DVec3, fold: bool) -> (u16, Tissue) {
        let nr = self.nearest(q);
        if nr.f <= 1.0 {
            let label = if (q - self.cut_point).dot(self.cut_normal) < 0.0 {
                1
            } else {
                2
            };
            return (label, Tissue::GreyMatter);
        }
        if nr.f > 1.44 && self.amygdala.contains(q) {
            return (0, Tissue::GreyMatter);
        }
        let (u, v, a, h) = (nr.u, nr.v, nr.a, nr.h);
        let gap = (nr.f.sqrt() - 1.0) * 0.5 * (a + h); // ~ mm from the surface
        // Temporal horn over the superolateral surface, behind a ~0.8 mm alveus.
        if nr.s > 0.02
            && nr.s < 0.92
            && u < 0.4 * a
            && v > -0.2 * h
            && gap > 0.8
            && gap < 0.8 + self.horn_thickness
        {
            return (0, Tissue::Csf);
        }
        // Ambient cistern medially.
        if nr.s > 0.2 && u > a + 1.5 && u < a + 5.0 && v.abs() < 1.2 * h {
            return (0, Tissue::Csf);
        }
        // Parahippocampal gyrus below, deeper temporal cortex further down.
        if v < -h - 1.5 && v > -h - 7.0 && u > -0.5 * a && u < a + 6.0 {
            return (0, Tissue::GreyMatter);
        }
        if gap > 4.0 {
            let at = if fold {
                mirror_into(q, &self.texture_box)
            } else {
                q
            };
            let t = self.texture.eval(at).x;
            if t > 0.6 {
                return (0, Tissue::Csf);
            }
            if t > 0.22 {
                return (0, Tissue::GreyMatter);
            }
        }
        (0, Tissue::WhiteMatter)
    }
}

/// `p` reflected into `b` along each axis (a triangle wave, so continuous); `p` itself, bit for
/// bit, where it lies inside.
fn mirror_into(p: DVec3, b: &Aabb) -> DVec3 {
    if b.contains(p) {
        return p;
    }
    let fold = |x: f64, lo: f64, hi: f64| {
        if x >= lo && x <= hi {
            return x;
        }
        let len = hi - lo;
        let t = (x - lo).rem_euclid(2.0 * len);
        lo + if t > len { 2.0 * len - t } else { t }
    };
    DVec3::new(
        fold(p.x, b.min.x, b.max.x),
        fold(p.y, b.min.y, b.max.y),
        fold(p.z, b.min.z, b.max.z),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mirroring_is_the_identity_inside_and_continuous_outside() {
        let b = Aabb {
            min: DVec3::new(-10.0, 0.0, 5.0),
            max: DVec3::new(10.0, 4.0, 6.0),
        };
        let inside = DVec3::new(0.1 + 1e-13, 3.999, 5.5);
        assert_eq!(mirror_into(inside, &b).to_array(), inside.to_array());
        // Reflected at the faces: just outside maps just inside, one box length out maps to the
        // opposite face, and every image lies in the box.
        let p = mirror_into(DVec3::new(10.5, -1.0, 6.25), &b);
        assert!((p - DVec3::new(9.5, 1.0, 5.75)).length() < 1e-12, "{p}");
        let q = mirror_into(DVec3::new(30.0, 8.0, 7.0), &b);
        assert!((q - DVec3::new(-10.0, 0.0, 5.0)).length() < 1e-12, "{q}");
        for i in -400..400 {
            let x = i as f64 * 0.37;
            let m = mirror_into(DVec3::new(x, x, x), &b);
            assert!(b.contains(m), "{x} → {m}");
            let n = mirror_into(DVec3::new(x + 0.01, x + 0.01, x + 0.01), &b);
            assert!((m - n).abs().max_element() <= 0.01 + 1e-9, "jump at {x}");
        }
    }
}
