//! Moves template vertices so that every part is a sphere while walls stay shared and flat.
//!
//! Each part p has a sphere (c_p, R_p); the wall between parts a and b lies in their power
//! plane |x − c_a|² − R_a² = |x − c_b|² − R_b², so a junction vertex (on a wall and on the
//! outer faces of both parts) lies on the circle where both spheres and the plane meet, and a
//! vertex where three walls meet lies on the common line of their planes. A vertex's
//! constraints are the spheres of the parts whose outer faces touch it and the planes of the
//! walls that touch it; it is projected exactly onto their intersection, then relaxed within
//! it.

use crate::mesh::topology::Topology;
use crate::mesh::{ClassKind, LabeledMesh};
use glam::DVec3;

/// A part's sphere: spherification puts the part's outer faces on it, and walls lie in the
/// power planes of pairs of spheres.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Sphere {
    /// Centre, in the frame of the mesh it belongs to.
    pub centre: DVec3,
    /// Radius, in the same units.
    pub radius: f64,
}

/// The plane n · x = offset.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Plane {
    normal: DVec3,
    offset: f64,
}

fn power_plane(a: Sphere, b: Sphere) -> Plane {
    let d = b.centre - a.centre;
    let offset = (b.centre.length_squared() - a.centre.length_squared() - b.radius * b.radius
        + a.radius * a.radius)
        / 2.0;
    let len = d.length();
    Plane {
        normal: d / len,
        offset: offset / len,
    }
}

/// What a vertex must lie on.
#[derive(Clone, Debug, Default, PartialEq)]
struct Constraint {
    /// Sorted class ids (spheres of parts, planes of walls): defines who its neighbours are.
    classes: Vec<u32>,
    sphere: Option<Sphere>,
    planes: Vec<Plane>,
}

impl Constraint {
    /// Closest point (approximately, exactly for one plane + one sphere) of the intersection:
    /// first the affine intersection of the planes, then the sphere within it.
    fn project(&self, p: DVec3) -> DVec3 {
        // Orthonormalise the planes (they may be dependent, e.g. three power planes sharing
        // a line), carrying their offsets along.
        let mut basis: Vec<(DVec3, f64)> = Vec::new();
        for plane in &self.planes {
            let (mut n, mut o) = (plane.normal, plane.offset);
            for &(q, qo) in &basis {
                let k = n.dot(q);
                n -= q * k;
                o -= qo * k;
            }
            let len = n.length();
            if len > 1e-6 {
                basis.push((n / len, o / len));
            }
        }
        let onto = |x: DVec3| basis.iter().fold(x, |x, &(n, o)| x - n * (n.dot(x) - o));
        let x = onto(p);
        let Some(s) = self.sphere else { return x };
        // The sphere's centre projected into the affine subspace, and the remaining radius.
        let c = onto(s.centre);
        let r2 = s.radius * s.radius - c.distance_squared(s.centre);
        if r2 <= 0.0 {
            return x; // inconsistent constraints: the checks downstream will say so
        }
        let r = r2.sqrt();
        let mut dir = x - c;
        match basis.len() {
            0 | 1 => {}
            2 => {
                // Within a line: the nearer of its two sphere crossings.
                let axis = basis[0].0.cross(basis[1].0).normalize();
                dir = axis * dir.dot(axis).signum();
            }
            _ => return x,
        }
        if dir.length_squared() < 1e-24 {
            return x;
        }
        c + dir.normalize() * r
    }
}

/// Projects every vertex onto its constraints, then relaxes vertices by Jacobi rounds towards
/// their like-constrained neighbours, re-projecting each time: wall vertices for `iterations`
/// rounds, vertices on spheres only for the first `sphere_iterations`. Junction vertices (on
/// a sphere and a plane) stay where projection put them.
pub fn spherify(
    mesh: &mut LabeledMesh,
    spheres: &[Sphere],
    iterations: usize,
    sphere_iterations: usize,
) {
    let n = mesh.num_vertices();
    let mut touching: Vec<Vec<u32>> = vec![Vec::new(); n];
    for (t, &c) in mesh.triangles.iter().zip(&mesh.face_class) {
        for &v in t {
            touching[v as usize].push(c);
        }
    }
    let constraints: Vec<Constraint> = touching
        .into_iter()
        .map(|mut classes| {
            classes.sort_unstable();
            classes.dedup();
            let mut constraint = Constraint {
                classes,
                ..Default::default()
            };
            for &c in &constraint.classes {
                match mesh.classes.classes[c as usize].kind {
                    ClassKind::Part => {
                        constraint.sphere.get_or_insert(spheres[c as usize]);
                    }
                    ClassKind::Wall { a, b } => {
                        constraint
                            .planes
                            .push(power_plane(spheres[a as usize], spheres[b as usize]));
                    }
                }
            }
            constraint
        })
        .collect();
    // Inside a flat wall with its boundary held on the circles, smoothing converges to a Tutte
    // embedding, which cannot fold, so walls get many rounds. On a sphere, a patch larger than
    // a hemisphere slides towards its short side and folds if smoothed for long, so spheres
    // get only the few rounds that unpinch triangles next to the held junctions.
    let topo = Topology::new(n, &mesh.triangles);
    let neighbours: Vec<Vec<u32>> = (0..n)
        .map(|v| {
            if constraints[v].sphere.is_some() && !constraints[v].planes.is_empty() {
                return Vec::new();
            }
            let own = &constraints[v].classes;
            topo.vertex_neighbors
                .row(v)
                .iter()
                .copied()
                .filter(|&w| {
                    own.iter()
                        .all(|c| constraints[w as usize].classes.contains(c))
                })
                .collect()
        })
        .collect();
    let mut p: Vec<DVec3> = mesh
        .positions
        .iter()
        .enumerate()
        .map(|(v, x)| constraints[v].project(x.as_dvec3()))
        .collect();
    for round in 0..iterations {
        let next: Vec<DVec3> = (0..n)
            .map(|v| {
                let nb = &neighbours[v];
                let on_sphere = constraints[v].sphere.is_some();
                if nb.is_empty() || (on_sphere && round >= sphere_iterations) {
                    return p[v];
                }
                let mean = nb.iter().map(|&w| p[w as usize]).sum::<DVec3>() / nb.len() as f64;
                constraints[v].project(mean)
            })
            .collect();
        p = next;
    }
    mesh.positions = p.iter().map(|x| x.as_vec3()).collect();
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn power_plane_of_equal_spheres_is_the_bisector() {
        let a = Sphere {
            centre: DVec3::ZERO,
            radius: 2.0,
        };
        let b = Sphere {
            centre: DVec3::new(4.0, 0.0, 0.0),
            radius: 2.0,
        };
        let plane = power_plane(a, b);
        assert!((plane.normal - DVec3::X).length() < 1e-12);
        assert!((plane.offset - 2.0).abs() < 1e-12);
    }

    #[test]
    fn projection_onto_circle_and_line_crossing() {
        let a = Sphere {
            centre: DVec3::ZERO,
            radius: 2.0,
        };
        let b = Sphere {
            centre: DVec3::new(2.0, 0.0, 0.0),
            radius: 2.0,
        };
        let circle = Constraint {
            classes: vec![],
            sphere: Some(a),
            planes: vec![power_plane(a, b)],
        };
        let x = circle.project(DVec3::new(5.0, 3.0, 0.0));
        // Circle x = 1, radius √3, nearest point in the +y direction.
        assert!((x - DVec3::new(1.0, 3f64.sqrt(), 0.0)).length() < 1e-12);
        let y_plane = Plane {
            normal: DVec3::Y,
            offset: 0.0,
        };
        let point = Constraint {
            classes: vec![],
            sphere: Some(a),
            planes: vec![power_plane(a, b), y_plane],
        };
        let x = point.project(DVec3::new(0.0, 0.5, -4.0));
        assert!(
            (x - DVec3::new(1.0, 0.0, -(3f64.sqrt()))).length() < 1e-12,
            "{x}"
        );
    }
}
