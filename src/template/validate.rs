//! The complete check of a [`TemplateSpec`], run before anything indexes with it: counts
//! within [`crate::limits`] first, then every name, reference and number, each refusal
//! naming the field (its JSON path, `cells[2].part`) and the value it holds.
//!
//! Specs come from users, training configs and weights files (where the page loads them),
//! so after this check nothing downstream may panic on a spec: names resolve to parts (not
//! walls), every index is in range, nothing is used twice, every number is finite.

use super::spec::TemplateSpec;
use super::{TemplateError, square_direction};
use crate::limits::{self, MAX_CELL_COORDINATE};
use crate::mesh::classes::is_class_name;
use std::collections::{HashMap, HashSet};

fn invalid(field: String, message: String) -> TemplateError {
    TemplateError::Invalid { field, message }
}

fn colour_ok(c: &[f32; 3]) -> bool {
    c.iter().all(|v| (0.0..=1.0).contains(v))
}

impl TemplateSpec {
    /// Checks the whole spec; `Ok` means [`TemplateSpec::class_table`] and the cell placement
    /// can index with it. Linear in its size, and refused by a limit before any per-item work
    /// when a count is too large.
    pub fn validate(&self) -> Result<(), TemplateError> {
        limits::MAX_PARTS.check("parts in the template spec", self.parts.len())?;
        limits::MAX_TEMPLATE_CELLS.check("cells in the template spec", self.cells.len())?;
        limits::MAX_WALLS.check("walls in the template spec", self.walls.len())?;
        if self.parts.is_empty() {
            return Err(invalid(
                "parts".into(),
                "is empty: list at least one part".into(),
            ));
        }
        let parts = self.check_parts()?;
        let walls = self.check_walls(&parts)?;
        self.check_cells(&parts, &walls)
    }

    /// Part name → part id, after checking names and colours.
    fn check_parts(&self) -> Result<HashMap<&str, usize>, TemplateError> {
        let mut ids = HashMap::with_capacity(self.parts.len());
        for (i, p) in self.parts.iter().enumerate() {
            let field = || format!("parts[{i}].name");
            if !is_class_name(&p.name) {
                return Err(invalid(
                    field(),
                    format!("{:?} must be non-empty [A-Za-z0-9_]", p.name),
                ));
            }
            if let Some(first) = ids.insert(p.name.as_str(), i) {
                return Err(invalid(
                    field(),
                    format!("{:?} is used twice (also parts[{first}])", p.name),
                ));
            }
            if !colour_ok(&p.colour) {
                return Err(invalid(
                    format!("parts[{i}].colour"),
                    format!("{:?}: components must lie in [0, 1]", p.colour),
                ));
            }
        }
        Ok(ids)
    }

    /// The walls' class names (given or `<a>_<b>`), after checking that each joins two
    /// distinct parts, no pair twice, and that no class name repeats.
    fn check_walls(&self, parts: &HashMap<&str, usize>) -> Result<HashSet<String>, TemplateError> {
        let mut pairs: HashMap<(usize, usize), usize> = HashMap::with_capacity(self.walls.len());
        let mut names: HashSet<String> = HashSet::with_capacity(self.walls.len());
        for (i, w) in self.walls.iter().enumerate() {
            let mut ids = [0; 2];
            for (k, (id, name)) in ids.iter_mut().zip(&w.parts).enumerate() {
                *id = *parts.get(name.as_str()).ok_or_else(|| {
                    invalid(
                        format!("walls[{i}].parts[{k}]"),
                        format!("unknown part {name:?}"),
                    )
                })?;
            }
            if ids[0] == ids[1] {
                return Err(invalid(
                    format!("walls[{i}].parts"),
                    format!("{:?}: a wall joins two different parts", w.parts),
                ));
            }
            let (a, b) = (ids[0].min(ids[1]), ids[0].max(ids[1]));
            if let Some(first) = pairs.insert((a, b), i) {
                return Err(invalid(
                    format!("walls[{i}].parts"),
                    format!(
                        "{:?}: a second wall between these parts (also walls[{first}])",
                        w.parts
                    ),
                ));
            }
            let name = w
                .name
                .clone()
                .unwrap_or_else(|| format!("{}_{}", self.parts[a].name, self.parts[b].name));
            let field = format!("walls[{i}].name");
            if !is_class_name(&name) {
                return Err(invalid(
                    field,
                    format!("{name:?} must be non-empty [A-Za-z0-9_]"),
                ));
            }
            if parts.contains_key(name.as_str()) || names.contains(&name) {
                return Err(invalid(
                    field,
                    format!("class name {name:?} is used twice; give the wall another \"name\""),
                ));
            }
            if !colour_ok(&w.colour) {
                return Err(invalid(
                    format!("walls[{i}].colour"),
                    format!("{:?}: components must lie in [0, 1]", w.colour),
                ));
            }
            names.insert(name);
        }
        Ok(names)
    }

    /// Cell names unique, placement and glue valid, every number finite, and each part given
    /// exactly one cell or half cell.
    fn check_cells(
        &self,
        parts: &HashMap<&str, usize>,
        walls: &HashSet<String>,
    ) -> Result<(), TemplateError> {
        let mut cells: HashMap<&str, usize> = HashMap::with_capacity(self.cells.len());
        let mut cell_of: Vec<Option<usize>> = vec![None; self.parts.len()];
        for (i, c) in self.cells.iter().enumerate() {
            if let Some(first) = cells.get(c.name.as_str()) {
                return Err(invalid(
                    format!("cells[{i}].name"),
                    format!("cell name {:?} is used twice (also cells[{first}])", c.name),
                ));
            }
            match (&c.at, &c.glued_to) {
                (Some(_), Some(_)) => {
                    return Err(invalid(
                        format!("cells[{i}]"),
                        format!(
                            "cell {:?}: give either \"at\" or \"glued_to\", not both",
                            c.name
                        ),
                    ));
                }
                (Some(at), None) => {
                    let bound = MAX_CELL_COORDINATE.max as f64;
                    if !at.iter().all(|x| x.is_finite() && x.abs() <= bound) {
                        return Err(invalid(
                            format!("cells[{i}].at"),
                            format!(
                                "{at:?}: each coordinate must be finite, at most {bound} in \
                                 magnitude (printmesh::limits::{})",
                                MAX_CELL_COORDINATE.name
                            ),
                        ));
                    }
                }
                (None, Some(glue)) => {
                    if !cells.contains_key(glue.cell.as_str()) {
                        return Err(invalid(
                            format!("cells[{i}].glued_to.cell"),
                            format!(
                                "cell {:?} is glued to {:?}, which is not an earlier cell",
                                c.name, glue.cell
                            ),
                        ));
                    }
                    if square_direction(glue.direction).is_none() {
                        return Err(invalid(
                            format!("cells[{i}].glued_to.direction"),
                            format!(
                                "{:?} is not a square's normal (one axis, or two non-zero ±1 \
                                 components)",
                                glue.direction
                            ),
                        ));
                    }
                }
                (None, None) => {}
            }
            let mut claim = |field: String, name: &str| -> Result<(), TemplateError> {
                let Some(&p) = parts.get(name) else {
                    let message = if walls.contains(name) {
                        format!("{name:?} is a wall, not a part: a cell is one of the \"parts\"")
                    } else {
                        format!("unknown part {name:?}")
                    };
                    return Err(invalid(field, message));
                };
                if let Some(first) = cell_of[p] {
                    return Err(invalid(
                        field,
                        format!(
                            "part {name:?} is given more than one cell (also cells[{first}]); \
                             one cell (or half cell) per part"
                        ),
                    ));
                }
                cell_of[p] = Some(i);
                Ok(())
            };
            match (&c.part, &c.split) {
                (Some(part), None) => claim(format!("cells[{i}].part"), part)?,
                (None, Some(split)) => {
                    let n = split.normal;
                    let len = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
                    if !(len.is_finite() && len > 1e-9) {
                        return Err(invalid(
                            format!("cells[{i}].split.normal"),
                            format!("{n:?}: the split normal must be finite and non-zero"),
                        ));
                    }
                    claim(format!("cells[{i}].split.positive"), &split.positive)?;
                    claim(format!("cells[{i}].split.negative"), &split.negative)?;
                }
                _ => {
                    return Err(invalid(
                        format!("cells[{i}]"),
                        format!(
                            "cell {:?}: give exactly one of \"part\" or \"split\"",
                            c.name
                        ),
                    ));
                }
            }
            cells.insert(c.name.as_str(), i);
        }
        if let Some(k) = cell_of.iter().position(Option::is_none) {
            return Err(invalid(
                format!("parts[{k}]"),
                format!("part {:?} has no cell", self.parts[k].name),
            ));
        }
        Ok(())
    }
}
