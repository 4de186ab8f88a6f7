//! Unified templates: parts glued from rhombicuboctahedra so that neighbouring parts share
//! their wall faces by construction, subdivided, then made spherical part by part.

pub mod assemble;
pub mod cell;
pub mod data;
pub mod spec;
pub mod spherify;
mod validate;

use crate::limits::{self, LimitExceeded};
use crate::mesh::{ClassInfo, ClassKind, ClassTable, ClassTableError, LabeledMesh};
use assemble::{PlacedCell, assemble};
use cell::{ConvexCell, SQUARE_DISTANCE};
use glam::{DVec3, Vec3};
pub use spec::{Organ, TemplateSpec, UnknownOrgan};
pub use spherify::Sphere;
use spherify::spherify;
use std::collections::HashMap;

/// Subdivision levels above this would give millions of faces from a template
/// ([`limits::MAX_SUBDIVISION_LEVELS`]).
pub const MAX_LEVELS: u32 = limits::MAX_SUBDIVISION_LEVELS.max as u32;
/// Wall relaxation rounds after each level: enough to spread the subdivided wall over its
/// disk, cheap because every level starts from the previous, already relaxed, one.
const SMOOTHING_ROUNDS: usize = 40;
/// Of those, the rounds that also move the vertices on spheres: enough to unpinch triangles
/// next to the junction circles, few enough that a patch larger than a hemisphere does not
/// slide (measured: 40 rounds fold the heart, 0 rounds fold the lungs at level 3; 10 gives
/// the best minimum angles, valid up to level 5).
const OUTER_ROUNDS: usize = 10;

/// Why a template could not be built; every variant names what to change in the spec.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum TemplateError {
    /// The spec text does not parse (serde's message: line, column, unknown field).
    #[error("template spec is not valid JSON: {0}")]
    Json(String),
    /// A data-based template's mesh does not fit its spec, or the cells cannot be placed as
    /// the spec says (a split plane that misses its cell).
    #[error("template spec: {0}")]
    Spec(String),
    /// A value of the spec is invalid: it names nothing (an unknown part, a wall where a part
    /// belongs), repeats, or is out of range. `field` is its JSON path (`cells[2].part`) and
    /// the message quotes the value.
    #[error("template spec: {field}: {message}")]
    Invalid {
        /// Where in the spec, e.g. `cells[2].part`.
        field: String,
        /// The value and what is wrong with it.
        message: String,
    },
    /// A count of the spec (parts, cells, walls) or of the built mesh (faces) exceeds its
    /// limit in [`crate::limits`].
    #[error("template spec: {0}")]
    Limit(#[from] LimitExceeded),
    /// The class table the spec gives is inconsistent (names, colours, walls).
    #[error("template spec: {0}")]
    Classes(#[from] ClassTableError),
    /// The cells of these two parts share a face, but the spec has no wall between them.
    #[error(
        "parts {0} and {1} touch, but the spec declares no wall between them: add one to \"walls\""
    )]
    UndeclaredWall(String, String),
    /// The spec declares this wall, but its parts' cells share no face.
    #[error("wall {0} is declared, but its two parts do not touch")]
    MissingWall(String),
    /// The glued cells do not form a valid mesh (three cells on one face, ...).
    #[error("invalid cell arrangement: {0}")]
    Arrangement(String),
    /// More subdivision levels than [`MAX_LEVELS`].
    #[error("{}", levels_exceeded(*.0))]
    TooManyLevels(u32),
}

fn levels_exceeded(levels: u32) -> String {
    match limits::MAX_SUBDIVISION_LEVELS.check("subdivision levels", levels) {
        Err(e) => e.to_string(),
        Ok(()) => format!("{levels} subdivision levels"),
    }
}

/// A built template: the labelled mesh in its own frame (centred, largest half-extent 1).
///
/// This is the shape every reconstruction starts from: alignment maps it into the scan and
/// the decoder only moves its vertices and subdivides it, so the walls shared here stay
/// shared in the output.
#[derive(Clone, Debug, PartialEq)]
pub struct Template {
    /// The spec it was built from (travels in weights files to rebuild it).
    pub spec: TemplateSpec,
    /// Subdivision levels applied (each multiplies the face count by 4); 0 for a data-based
    /// template.
    pub levels: u32,
    /// The unified mesh: the spec's parts and walls, in the template frame (unitless).
    pub mesh: LabeledMesh,
    /// Each part's sphere (indexed by part class id), in the template frame: the part's
    /// outer faces lie on it, and its centre is where alignment maps the part's centroid.
    pub part_spheres: Vec<Sphere>,
}

impl Template {
    /// The built-in template of `organ` (src/template/presets/) at `levels` subdivisions.
    pub fn preset(organ: Organ, levels: u32) -> Result<Self, TemplateError> {
        let spec = TemplateSpec::from_json(organ.spec_json())?;
        Self::build(spec, levels)
    }

    /// Glues the cells, then alternates subdivision and spherification `levels` times.
    pub fn build(spec: TemplateSpec, levels: u32) -> Result<Self, TemplateError> {
        if levels > MAX_LEVELS {
            return Err(TemplateError::TooManyLevels(levels));
        }
        let classes = spec.class_table()?;
        let (cells, spheres) = spec.place_cells(&classes)?;
        let mut mesh = assemble(&cells, &classes)?;
        // The faces of every level are known now: refuse before subdividing, not after.
        let faces = (mesh.num_faces() as u64).saturating_mul(1 << (2 * levels));
        limits::MAX_TEMPLATE_FACES
            .check(&format!("faces of the template at level {levels}"), faces)?;
        spherify(&mut mesh, &spheres, SMOOTHING_ROUNDS, OUTER_ROUNDS);
        for _ in 0..levels {
            mesh = mesh.subdivide();
            spherify(&mut mesh, &spheres, SMOOTHING_ROUNDS, OUTER_ROUNDS);
        }
        let (centre, scale) = normalise(&mut mesh);
        // Cells on top of each other give coincident spheres and no wall planes: say so
        // rather than hand on NaN positions.
        mesh.validate()
            .map_err(|e| TemplateError::Arrangement(e.to_string()))?;
        let part_spheres = spheres
            .iter()
            .map(|s| Sphere {
                centre: (s.centre - centre) * scale,
                radius: s.radius * scale,
            })
            .collect();
        Ok(Self {
            spec,
            levels,
            mesh,
            part_spheres,
        })
    }
}

/// Centres the bounding box at the origin and scales its largest half-extent to 1; returns
/// the old centre and the scale applied.
fn normalise(mesh: &mut LabeledMesh) -> (DVec3, f64) {
    let (lo, hi) = mesh
        .positions
        .iter()
        .fold((Vec3::INFINITY, Vec3::NEG_INFINITY), |(lo, hi), &p| {
            (lo.min(p), hi.max(p))
        });
    let centre = (lo + hi) / 2.0;
    let half = ((hi - lo) / 2.0).max_element().max(f32::MIN_POSITIVE);
    mesh.map_positions(|p| (p - centre) / half);
    (centre.as_dvec3(), 1.0 / half as f64)
}

impl TemplateSpec {
    /// Parses a spec (the schema of src/template/presets/*.json; unknown fields are refused).
    pub fn from_json(text: &str) -> Result<Self, TemplateError> {
        serde_json::from_str(text).map_err(|e| TemplateError::Json(e.to_string()))
    }

    /// Parts first (ids in spec order), then walls (a < b by part id), after
    /// [`TemplateSpec::validate`].
    pub fn class_table(&self) -> Result<ClassTable, TemplateError> {
        self.validate()?;
        let ids = self.part_ids();
        let part_id = |name: &str| {
            ids.get(name)
                .copied()
                .ok_or_else(|| TemplateError::Spec(format!("unknown part {name:?}")))
        };
        let mut classes: Vec<ClassInfo> = self
            .parts
            .iter()
            .map(|p| ClassInfo {
                name: p.name.clone(),
                colour: p.colour,
                kind: ClassKind::Part,
                supervised: true,
            })
            .collect();
        for w in &self.walls {
            let (p, q) = (part_id(&w.parts[0])?, part_id(&w.parts[1])?);
            let (a, b) = (p.min(q), p.max(q));
            let name = w.name.clone().unwrap_or_else(|| {
                format!(
                    "{}_{}",
                    self.parts[a as usize].name, self.parts[b as usize].name
                )
            });
            classes.push(ClassInfo {
                name,
                colour: w.colour,
                kind: ClassKind::Wall { a, b },
                supervised: w.supervised,
            });
        }
        let table = ClassTable { classes };
        table.validate()?;
        Ok(table)
    }

    /// Part name → part class id (parts only: a wall's name is no part).
    fn part_ids(&self) -> HashMap<&str, u32> {
        let ids = self.parts.iter().enumerate();
        ids.map(|(i, p)| (p.name.as_str(), i as u32)).collect()
    }

    /// Places and splits the cells; returns them with one sphere per part (its cell's or
    /// half-cell's vertex centroid and the radius reaching its farthest vertex).
    fn place_cells(
        &self,
        classes: &ClassTable,
    ) -> Result<(Vec<PlacedCell>, Vec<Sphere>), TemplateError> {
        let spec_err = |m: String| TemplateError::Spec(m);
        // Parts only, never `classes.id_of`: a wall's id would index past the spheres.
        let ids = self.part_ids();
        let part_id = |name: &str| {
            ids.get(name)
                .copied()
                .ok_or_else(|| spec_err(format!("unknown part {name:?}")))
        };
        let mut centres: HashMap<&str, DVec3> = HashMap::with_capacity(self.cells.len());
        let mut cells: Vec<PlacedCell> = Vec::new();
        let mut splits: Vec<(usize, DVec3, f64, DVec3)> = Vec::new();
        let mut spheres: Vec<Option<Sphere>> = vec![None; self.parts.len()];
        // A part's sphere comes from its cell as placed, before neighbours' cuts add vertices.
        let mut add = |cells: &mut Vec<PlacedCell>, cell: ConvexCell, part: u32| {
            let Some(slot) = spheres.get_mut(part as usize) else {
                return Err(spec_err(format!("class {part} is not a part")));
            };
            if slot.is_some() {
                let name = &classes.classes[part as usize].name;
                return Err(spec_err(format!(
                    "part {name:?} is given more than one cell; one cell (or half cell) per part"
                )));
            }
            let centre = cell.vertex_centroid();
            let radius = cell
                .vertices
                .iter()
                .map(|v| v.distance(centre))
                .fold(0.0, f64::max);
            *slot = Some(Sphere { centre, radius });
            cells.push(PlacedCell { cell, part });
            Ok(())
        };
        for c in &self.cells {
            if centres.contains_key(c.name.as_str()) {
                return Err(spec_err(format!("cell name {:?} is used twice", c.name)));
            }
            let centre = match (&c.at, &c.glued_to) {
                (Some(at), None) => DVec3::from(*at),
                (None, None) => DVec3::ZERO,
                (None, Some(glue)) => {
                    let base = *centres.get(glue.cell.as_str()).ok_or_else(|| {
                        spec_err(format!(
                            "cell {:?} is glued to {:?}, which is not an earlier cell",
                            c.name, glue.cell
                        ))
                    })?;
                    base + 2.0 * SQUARE_DISTANCE * square_direction(glue.direction).ok_or_else(|| {
                        spec_err(format!(
                            "cell {:?}: direction {:?} is not a square's normal (one axis, or two non-zero ±1 components)",
                            c.name, glue.direction
                        ))
                    })?
                }
                (Some(_), Some(_)) => {
                    return Err(spec_err(format!(
                        "cell {:?}: give either \"at\" or \"glued_to\", not both",
                        c.name
                    )));
                }
            };
            if !centre.is_finite() {
                return Err(spec_err(format!("cell {:?}: centre is not finite", c.name)));
            }
            centres.insert(c.name.as_str(), centre);
            let cell = ConvexCell::rhombicuboctahedron(centre);
            match (&c.part, &c.split) {
                (Some(part), None) => add(&mut cells, cell, part_id(part)?)?,
                (None, Some(split)) => {
                    let normal = DVec3::from(split.normal);
                    if !normal.is_finite() || normal.length() <= 1e-9 {
                        return Err(spec_err(format!(
                            "cell {:?}: split normal must be non-zero",
                            c.name
                        )));
                    }
                    let normal = normal.normalize();
                    let offset = normal.dot(centre);
                    let (pos, neg) = cell.split(normal, offset).ok_or_else(|| {
                        spec_err(format!("cell {:?}: split plane misses the cell", c.name))
                    })?;
                    splits.push((cells.len(), normal, offset, centre));
                    add(&mut cells, pos, part_id(&split.positive)?)?;
                    add(&mut cells, neg, part_id(&split.negative)?)?;
                }
                _ => {
                    return Err(spec_err(format!(
                        "cell {:?}: give exactly one of \"part\" or \"split\"",
                        c.name
                    )));
                }
            }
        }
        // Neighbours glued to a split cell get the cut too, so the glued faces stay conforming.
        for &(first, normal, offset, centre) in &splits {
            let whole = ConvexCell::rhombicuboctahedron(centre);
            let glued = whole.face_loops();
            for (i, placed) in cells.iter_mut().enumerate() {
                if i != first && i != first + 1 {
                    placed.cell.split_glued_faces(&glued, normal, offset);
                }
            }
        }
        let spheres = spheres
            .into_iter()
            .zip(&self.parts)
            .map(|(s, p)| s.ok_or_else(|| spec_err(format!("part {:?} has no cell", p.name))))
            .collect::<Result<_, _>>()?;
        Ok((cells, spheres))
    }
}

/// Unit normal of a square, if `d` names one: one ±1 axis, or two ±1 components.
fn square_direction(d: [i32; 3]) -> Option<DVec3> {
    let nonzero = d.iter().filter(|&&x| x != 0).count();
    let unit = d.iter().all(|&x| (-1..=1).contains(&x));
    (unit && (nonzero == 1 || nonzero == 2))
        .then(|| DVec3::new(d[0] as f64, d[1] as f64, d[2] as f64).normalize())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn heart_spec() -> TemplateSpec {
        TemplateSpec::from_json(Organ::Heart.spec_json()).unwrap()
    }

    #[test]
    fn presets_parse_and_name_their_classes() {
        let t = heart_spec().class_table().unwrap();
        let names: Vec<&str> = t.classes.iter().map(|c| c.name.as_str()).collect();
        assert_eq!(
            names,
            ["LV", "RV", "LA", "RA", "LV_RV", "LV_LA", "RV_RA", "LA_RA"]
        );
        let la_ra = t.id_of("LA_RA").unwrap();
        assert!(!t.classes[la_ra as usize].supervised);
        assert_eq!(t.wall_parts(la_ra), Some(["LA", "RA"]));
        assert_eq!("Lungs".parse::<Organ>(), Ok(Organ::Lungs));
        assert!(
            "liver"
                .parse::<Organ>()
                .unwrap_err()
                .to_string()
                .contains("heart, hippocampus or lungs")
        );
    }

    #[test]
    fn a_touching_pair_without_a_declared_wall_is_refused() {
        let mut spec = heart_spec();
        spec.walls.retain(|w| w.parts != ["LA", "RA"]);
        assert_eq!(
            Template::build(spec, 0),
            Err(TemplateError::UndeclaredWall("LA".into(), "RA".into()))
        );
    }

    #[test]
    fn a_declared_wall_between_parts_that_do_not_touch_is_refused() {
        let mut spec = heart_spec();
        spec.walls.push(spec::WallSpec {
            parts: ["LV".into(), "RA".into()],
            supervised: true,
            name: None,
            colour: [0.5; 3],
        });
        assert_eq!(
            Template::build(spec, 0),
            Err(TemplateError::MissingWall("LV_RA".into()))
        );
    }

    #[test]
    fn bad_specs_get_named_errors() {
        let mut spec = heart_spec();
        spec.cells[1].glued_to.as_mut().unwrap().direction = [1, 1, 1];
        let err = Template::build(spec, 0).unwrap_err().to_string();
        assert!(err.contains("not a square's normal"), "{err}");
        let mut spec = heart_spec();
        spec.cells[2].part = Some("LX".into());
        assert!(
            Template::build(spec, 0)
                .unwrap_err()
                .to_string()
                .contains("unknown part \"LX\"")
        );
        let mut spec = heart_spec();
        spec.cells[3].glued_to.as_mut().unwrap().cell = "nowhere".into();
        assert!(
            Template::build(spec, 0)
                .unwrap_err()
                .to_string()
                .contains("not an earlier cell")
        );
        assert_eq!(
            Template::preset(Organ::Heart, 7),
            Err(TemplateError::TooManyLevels(7))
        );
        assert!(matches!(
            TemplateSpec::from_json("{\"organ\": 3}"),
            Err(TemplateError::Json(_))
        ));
        let unknown_field = Organ::Heart
            .spec_json()
            .replacen("\"walls\"", "\"wals\"", 1);
        assert!(matches!(
            TemplateSpec::from_json(&unknown_field),
            Err(TemplateError::Json(_))
        ));
    }

    #[test]
    fn template_is_centred_in_the_unit_box() {
        let m = Template::preset(Organ::Hippocampus, 1).unwrap().mesh;
        let (lo, hi) = m
            .positions
            .iter()
            .fold((Vec3::INFINITY, Vec3::NEG_INFINITY), |(lo, hi), &p| {
                (lo.min(p), hi.max(p))
            });
        assert!(((hi - lo) / 2.0).max_element() - 1.0 < 1e-6);
        assert!(((hi + lo) / 2.0).length() < 1e-6);
    }

    /// A line of `n` cells glued along +x, one part each, walls between neighbours.
    fn chain_spec(n: usize) -> TemplateSpec {
        let parts = (0..n)
            .map(|i| spec::PartSpec {
                name: format!("p{i}"),
                colour: [0.5; 3],
            })
            .collect();
        let cells = (0..n)
            .map(|i| spec::CellSpec {
                name: format!("c{i}"),
                at: None,
                glued_to: (i > 0).then(|| spec::Glue {
                    cell: format!("c{}", i - 1),
                    direction: [1, 0, 0],
                }),
                part: Some(format!("p{i}")),
                split: None,
            })
            .collect();
        let walls = (1..n)
            .map(|i| spec::WallSpec {
                parts: [format!("p{}", i - 1), format!("p{i}")],
                supervised: true,
                name: None,
                colour: [0.5; 3],
            })
            .collect();
        TemplateSpec {
            organ: "chain".into(),
            description: String::new(),
            parts,
            cells,
            walls,
        }
    }

    fn invalid(spec: TemplateSpec) -> (String, String) {
        match Template::build(spec, 0) {
            Err(TemplateError::Invalid { field, message }) => (field, message),
            other => panic!("expected an invalid field, got {other:?}"),
        }
    }

    #[test]
    fn a_wall_named_as_a_cell_part_is_refused_not_indexed() {
        let mut spec = heart_spec();
        spec.cells[0].part = Some("LV_RV".into());
        let (field, message) = invalid(spec.clone());
        assert_eq!(field, "cells[0].part");
        assert!(
            message.contains("\"LV_RV\" is a wall, not a part"),
            "{message}"
        );
        // The same through a weights file's template and a split cell.
        assert!(Template::from_meta(spec, 1, None).is_err());
        let mut lungs = TemplateSpec::from_json(Organ::Lungs.spec_json()).unwrap();
        lungs.cells[1].split.as_mut().unwrap().negative = "LR_MR".into();
        assert_eq!(invalid(lungs).0, "cells[1].split.negative");
        let mut spec = heart_spec();
        spec.walls[0].parts[1] = "LV_LA".into();
        let (field, message) = invalid(spec);
        assert_eq!(field, "walls[0].parts[1]");
        assert_eq!(message, "unknown part \"LV_LA\"");
    }

    #[test]
    fn huge_counts_are_refused_by_their_limit_before_any_work() {
        let many = |n: usize| chain_spec(3).parts.into_iter().cycle().take(n).collect();
        let mut spec = heart_spec();
        spec.parts = many(300_000);
        let err = Template::build(spec, 0).unwrap_err();
        assert!(
            matches!(&err, TemplateError::Limit(e) if e.limit == limits::MAX_PARTS),
            "{err}"
        );
        assert_eq!(
            err.to_string(),
            "template spec: parts in the template spec is 300000, the limit is 255 \
             (printmesh::limits::MAX_PARTS)"
        );
        let mut spec = heart_spec();
        spec.cells = vec![spec.cells[0].clone(); 300_000];
        assert!(
            matches!(spec.validate(), Err(TemplateError::Limit(e)) if e.limit == limits::MAX_TEMPLATE_CELLS)
        );
        let mut spec = heart_spec();
        spec.walls = vec![spec.walls[0].clone(); 300_000];
        assert!(
            matches!(spec.validate(), Err(TemplateError::Limit(e)) if e.limit == limits::MAX_WALLS)
        );
        // The faces of the requested level are counted before subdividing.
        let err = Template::build(chain_spec(64), 6).unwrap_err().to_string();
        assert!(
            err.contains("faces of the template at level 6 is")
                && err.contains("(printmesh::limits::MAX_TEMPLATE_FACES)"),
            "{err}"
        );
        assert_eq!(
            Template::preset(Organ::Heart, 7).unwrap_err().to_string(),
            "subdivision levels is 7, the limit is 6 (printmesh::limits::MAX_SUBDIVISION_LEVELS)"
        );
    }

    #[test]
    fn the_presets_fit_the_face_limit_at_the_top_level() {
        for organ in Organ::ALL {
            let faces = Template::preset(organ, 0).unwrap().mesh.num_faces() as u64;
            assert!(
                faces << (2 * MAX_LEVELS) <= limits::MAX_TEMPLATE_FACES.max / 2,
                "{organ:?}: {faces}"
            );
        }
    }

    #[test]
    fn the_largest_spec_the_limits_allow_builds() {
        let n = limits::MAX_TEMPLATE_CELLS.usize();
        let t = Template::build(chain_spec(n), 0).unwrap();
        assert_eq!(t.mesh.classes.parts().count(), n);
        assert_eq!(t.mesh.classes.walls().count(), n - 1);
    }

    #[test]
    fn repeats_and_bad_numbers_name_their_field() {
        let mut spec = heart_spec();
        spec.parts[2].name = "LV".into();
        assert_eq!(invalid(spec).0, "parts[2].name");
        let mut spec = heart_spec();
        let mut reversed = spec.walls[0].clone();
        reversed.parts.reverse();
        spec.walls.push(reversed);
        let (field, message) = invalid(spec);
        assert_eq!(field, "walls[4].parts");
        assert!(
            message.contains("a second wall between these parts"),
            "{message}"
        );
        let mut spec = heart_spec();
        spec.walls[1].name = Some("RV".into());
        assert_eq!(invalid(spec).0, "walls[1].name");
        let mut spec = heart_spec();
        spec.walls[0].parts[1] = "LV".into();
        assert_eq!(invalid(spec).0, "walls[0].parts");
        let mut spec = heart_spec();
        spec.cells[3].name = "lv".into();
        assert_eq!(invalid(spec).0, "cells[3].name");
        let mut spec = heart_spec();
        spec.cells[3].part = Some("LV".into());
        let (field, message) = invalid(spec);
        assert_eq!(field, "cells[3].part");
        assert!(message.contains("is given more than one cell"), "{message}");
        let mut spec = heart_spec();
        spec.cells[0].at = Some([f64::NAN, 0.0, 0.0]);
        assert_eq!(invalid(spec).0, "cells[0].at");
        let mut spec = heart_spec();
        spec.cells[0].at = Some([1e300, 0.0, 0.0]);
        let (_, message) = invalid(spec);
        assert!(message.contains("MAX_CELL_COORDINATE"), "{message}");
        let mut spec = heart_spec();
        spec.parts[1].colour = [f32::INFINITY, 0.0, 0.0];
        assert_eq!(invalid(spec).0, "parts[1].colour");
        let mut lungs = TemplateSpec::from_json(Organ::Lungs.spec_json()).unwrap();
        lungs.cells[1].split.as_mut().unwrap().normal = [0.0, f64::INFINITY, 0.0];
        assert_eq!(invalid(lungs).0, "cells[1].split.normal");
        let mut spec = heart_spec();
        spec.cells.pop();
        let (field, message) = invalid(spec);
        assert_eq!(
            (field.as_str(), message.as_str()),
            ("parts[3]", "part \"RA\" has no cell")
        );
        let mut spec = heart_spec();
        spec.parts.clear();
        assert_eq!(invalid(spec).0, "parts");
    }
}
