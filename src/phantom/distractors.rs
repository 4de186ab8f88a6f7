//! Distractors: blobs and tubes of ordinary tissue scattered through the body away from the
//! organ, when `PhantomOptions::distractors` asks for them.
//!
//! Why: a real field of view holds much that looks like the organ at a coarse resolution —
//! on a bright-blood cardiac MR the great vessels, a fluid-filled stomach, bowel loops,
//! kidneys and spleen are as bright as the heart's blood. A phantom body whose abdomen is one
//! uniform block teaches a localiser that "the bright blob in the body is the heart", and on
//! the real MR it marks the great vessels 57 mm above it (results/heart/shift/README.md).
//! Shapes of the organ's own tissues (blood, myocardium, fat, liver, muscle, marrow) placed
//! anywhere but next to the organ make brightness alone useless, in the spirit of SynthSeg's
//! random label maps: what tells the organ apart is then its own shape and its surroundings.
//!
//! They only ever set the tissue of background voxels outside the organ's box (with its
//! margins for pose and deformation), so labels and the organ's neighbourhood are the same
//! with or without them.

use glam::{DMat3, DVec3};

use super::image::Tissue;
use super::shape::{Aabb, Capsule, Rng, random_rotation};

/// Tissues a distractor is made of: everything the organ phantoms draw inside a body that can
/// look like an organ (air and lung are dark in every modality and are left out).
const TISSUES: [Tissue; 8] = [
    Tissue::ArterialBlood,
    Tissue::VenousBlood,
    Tissue::Myocardium,
    Tissue::Fat,
    Tissue::Liver,
    Tissue::Muscle,
    Tissue::Marrow,
    Tissue::Csf,
];

/// Fewest and most distractors in a case.
const COUNT: (usize, usize) = (8, 24);

/// How far from the organ's box (mm; left-right, antero-posterior, cranio-caudal) a body is
/// assumed to reach: a torso is ~300 × 250 mm in cross-section and an abdomen follows the heart.
const BODY_REACH: DVec3 = DVec3::new(150.0, 120.0, 300.0);

/// Draws of a distractor's centre before it is given up (it must not reach the organ's box).
const PLACEMENT_TRIES: usize = 8;

/// One distractor's shape.
enum Shape {
    /// An ellipsoid turned by `rot` (world → its axes), semi-axes `r`.
    Ellipsoid { c: DVec3, rot: DMat3, r: DVec3 },
    /// A tube (vessel, bowel loop).
    Tube(Capsule),
}

/// The distractors of one case, in world (patient-axes, mm) coordinates of the grid.
pub(crate) struct Distractors {
    items: Vec<(Shape, Tissue)>,
}

/// Distance from `p` to the box `b` (0 inside).
fn distance_to_box(p: DVec3, b: &Aabb) -> f64 {
    let d = (b.min - p).max(p - b.max).max(DVec3::ZERO);
    d.length()
}

impl Distractors {
    /// Draws 8–24 distractors with centres uniform in the field of view `fov` within
    /// [`BODY_REACH`] of `organ`, each kept only if it cannot reach `organ` (its bounding
    /// sphere clear of the box; up to [`PLACEMENT_TRIES`] centres are drawn): ellipsoids of
    /// semi-axes 10–50 mm (60 %) or tubes 4–15 mm in radius and 40–150 mm long.
    pub fn sample(rng: &mut Rng, fov: &Aabb, organ: &Aabb) -> Self {
        // Centres where a body is: the field of view, but not beyond `BODY_REACH` of the organ
        // (most of a large field of view is air around the body).
        let near = Aabb {
            min: fov.min.max(organ.min - BODY_REACH),
            max: fov.max.min(organ.max + BODY_REACH),
        };
        let fov = &near;
        let count = (COUNT.0 + (rng.unit() * (COUNT.1 - COUNT.0 + 1) as f64) as usize).min(COUNT.1);
        let mut items = Vec::with_capacity(count);
        for _ in 0..count {
            let pick = (rng.unit() * TISSUES.len() as f64) as usize;
            let tissue = TISSUES[pick.min(TISSUES.len() - 1)];
            let tube = rng.unit() >= 0.6;
            let (r, len) = if tube {
                (DVec3::splat(rng.range(4.0, 15.0)), rng.range(40.0, 150.0))
            } else {
                (
                    DVec3::new(
                        rng.range(10.0, 50.0),
                        rng.range(10.0, 50.0),
                        rng.range(10.0, 50.0),
                    ),
                    0.0,
                )
            };
            let reach = if tube {
                r.x + 0.5 * len
            } else {
                r.max_element()
            };
            let rot = random_rotation(rng, 180.0);
            let placed = (0..PLACEMENT_TRIES).find_map(|_| {
                let c = DVec3::new(
                    rng.range(fov.min.x, fov.max.x),
                    rng.range(fov.min.y, fov.max.y),
                    rng.range(fov.min.z, fov.max.z),
                );
                (distance_to_box(c, organ) > reach).then_some(c)
            });
            let Some(c) = placed else { continue };
            let shape = if tube {
                let axis = rot * DVec3::Z * (0.5 * len);
                Shape::Tube(Capsule::new(c - axis, c + axis, r.x))
            } else {
                Shape::Ellipsoid {
                    c,
                    rot: rot.transpose(),
                    r,
                }
            };
            items.push((shape, tissue));
        }
        Self { items }
    }

    /// The tissue of the first distractor holding world point `p`, if any.
    pub fn tissue(&self, p: DVec3) -> Option<Tissue> {
        self.items.iter().find_map(|(shape, tissue)| {
            let inside = match shape {
                Shape::Ellipsoid { c, rot, r } => {
                    let u = (*rot * (p - *c)) / *r;
                    u.dot(u) <= 1.0
                }
                Shape::Tube(capsule) => capsule.contains(p),
            };
            inside.then_some(*tissue)
        })
    }

    /// How many distractors were placed.
    #[cfg(test)]
    pub fn len(&self) -> usize {
        self.items.len()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The box of half-side `half` around the origin.
    fn cube(half: f64) -> Aabb {
        Aabb {
            min: DVec3::splat(-half),
            max: DVec3::splat(half),
        }
    }

    #[test]
    fn distractors_keep_clear_of_the_organ_box() {
        let fov = cube(200.0);
        let organ = cube(60.0);
        let mut placed = 0;
        for seed in 0..20 {
            let d = Distractors::sample(&mut Rng::new(seed, 13), &fov, &organ);
            placed += d.len();
            assert!(d.len() <= COUNT.1);
            // A lattice over the organ's box: no distractor reaches into it.
            for i in 0..=12 {
                for j in 0..=12 {
                    for k in 0..=12 {
                        let p = organ.min + DVec3::new(i as f64, j as f64, k as f64) * 10.0;
                        assert_eq!(d.tissue(p), None, "seed {seed} at {p}");
                    }
                }
            }
        }
        // The field of view has room outside the box: most draws are placed.
        assert!(placed >= 20 * COUNT.0 / 2, "only {placed} placed");
    }

    #[test]
    fn a_field_of_view_inside_the_organ_box_gets_none() {
        let organ = cube(100.0);
        let fov = cube(90.0);
        for seed in 0..10 {
            assert_eq!(
                Distractors::sample(&mut Rng::new(seed, 13), &fov, &organ).len(),
                0
            );
        }
    }
}
