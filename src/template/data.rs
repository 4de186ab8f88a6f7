//! The data-based template of the supplementary ablation: instead of glued spheres, one
//! training subject's labels meshed into a unified surface (walls shared by construction),
//! decimated to about the preset's size, moved into the template frame (centred, largest
//! half-extent 1) and given the spec's class table, so every loss, metric and export treats it
//! exactly like the preset.

use super::spherify::Sphere;
use super::{Template, TemplateError, TemplateSpec};
use crate::mesh::LabeledMesh;
use crate::mesh::geometry::solid_moments;
use crate::surface::{LabelSpec, data_template};
use crate::volume::LabelVolume;
use glam::Vec3;
use serde::{Deserialize, Serialize};

/// A template mesh as it travels in a weights file (its classes are the file's class table).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TemplateMesh {
    /// Vertex positions, in the template frame.
    pub positions: Vec<[f32; 3]>,
    /// Vertex indices of each triangle.
    pub triangles: Vec<[u32; 3]>,
    /// Class id of each triangle.
    pub face_class: Vec<u32>,
}

impl TemplateMesh {
    /// The stored form of `mesh` (its class table is dropped: the file has its own).
    pub fn of(mesh: &LabeledMesh) -> Self {
        Self {
            positions: mesh.positions.iter().map(|p| p.to_array()).collect(),
            triangles: mesh.triangles.clone(),
            face_class: mesh.face_class.clone(),
        }
    }
}

fn invalid(what: impl std::fmt::Display) -> TemplateError {
    TemplateError::Spec(format!("data-based template: {what}"))
}

impl Template {
    /// The data-based template from `labels` (label value k + 1 = the spec's part k).
    pub fn from_labels(
        spec: TemplateSpec,
        labels: &LabelVolume,
        target_vertices: usize,
    ) -> Result<Self, TemplateError> {
        let table = spec.class_table()?;
        let names: Vec<(u16, &str)> = table
            .parts()
            .map(|c| (c as u16 + 1, table.classes[c as usize].name.as_str()))
            .collect();
        let (mut mesh, _) = data_template(labels, &LabelSpec::from_named(&names), target_vertices)
            .map_err(invalid)?;
        // The extractor numbers parts like the spec (label order); map its walls by their parts.
        let map = mesh.classes.matching(&table);
        for (c, m) in map.iter().enumerate() {
            if m.is_none() {
                return Err(invalid(format!(
                    "the labels have class {}, which the spec does not declare",
                    mesh.classes.classes[c].name
                )));
            }
        }
        for c in &mut mesh.face_class {
            *c = map[*c as usize].expect("checked above");
        }
        mesh.classes = table;
        let (lo, hi) = mesh.bounds();
        let centre = (lo + hi) * 0.5;
        let scale = 2.0 / (hi - lo).max_element();
        mesh.map_positions(|p| (p - centre) * scale);
        Self::from_mesh(spec, mesh)
    }

    /// A template around a given mesh (classes = the spec's): each part's sphere is the ball of
    /// the part's volume at its centroid, which alignment falls back to.
    pub fn from_mesh(spec: TemplateSpec, mesh: LabeledMesh) -> Result<Self, TemplateError> {
        if mesh.classes != spec.class_table()? {
            return Err(invalid("the mesh's classes are not the spec's"));
        }
        mesh.validate().map_err(invalid)?;
        let report = mesh.quality();
        if let Some(p) = report.parts.iter().find(|p| !p.is_valid_sphere()) {
            return Err(invalid(format!("part {} is not a closed sphere", p.name)));
        }
        let part_spheres = mesh
            .classes
            .parts()
            .map(|k| {
                let m = solid_moments(&mesh.positions, &mesh.closed_surface_triangles(k))
                    .ok_or_else(|| {
                        invalid(format!(
                            "part {} encloses no volume",
                            mesh.classes.classes[k as usize].name
                        ))
                    })?;
                Ok(Sphere {
                    centre: m.centroid,
                    radius: (3.0 * m.volume / (4.0 * std::f64::consts::PI)).cbrt(),
                })
            })
            .collect::<Result<_, TemplateError>>()?;
        Ok(Self {
            spec,
            levels: 0,
            mesh,
            part_spheres,
        })
    }

    /// Rebuilds the template a weights file describes: its stored mesh, or the spec's build.
    pub fn from_meta(
        spec: TemplateSpec,
        level: u32,
        mesh: Option<&TemplateMesh>,
    ) -> Result<Self, TemplateError> {
        let Some(m) = mesh else {
            return Self::build(spec, level);
        };
        let classes = spec.class_table()?;
        let positions = m.positions.iter().map(|&p| Vec3::from_array(p)).collect();
        let mesh = LabeledMesh::new(
            positions,
            m.triangles.clone(),
            m.face_class.clone(),
            classes,
        )
        .map_err(invalid)?;
        Self::from_mesh(spec, mesh)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::phantom::{PhantomOptions, generate};
    use crate::template::Organ;

    #[test]
    fn heart_data_template_is_a_valid_unified_template_in_the_template_frame() {
        let spec = TemplateSpec::from_json(Organ::Heart.spec_json()).unwrap();
        let p = generate(Organ::Heart, 0, &PhantomOptions::default()).unwrap();
        // 340 vertices: the size of the preset heart template at level 1.
        let t = Template::from_labels(spec.clone(), &p.labels, 340).unwrap();
        let report = t.mesh.quality();
        assert!(report.is_valid(), "{:?}", report.problems());
        assert!(
            t.mesh.num_vertices().abs_diff(340) <= 10,
            "{}",
            t.mesh.num_vertices()
        );
        // Every spec wall is there with faces (the phantom's chambers touch where the spec says).
        for w in t.mesh.classes.walls() {
            assert!(!t.mesh.faces_of_class(w).is_empty());
        }
        let lo = t
            .mesh
            .positions
            .iter()
            .fold(Vec3::INFINITY, |a, &p| a.min(p));
        let hi = t
            .mesh
            .positions
            .iter()
            .fold(Vec3::NEG_INFINITY, |a, &p| a.max(p));
        assert!(((hi - lo).max_element() - 2.0).abs() < 1e-4 && (lo + hi).length() < 1e-4);
        // Through the weights-file form and back: the same template.
        let back = Template::from_meta(spec, 0, Some(&TemplateMesh::of(&t.mesh))).unwrap();
        assert_eq!(back, t);
    }
}
