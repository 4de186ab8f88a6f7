//! The class table: the one source of truth for class ids, names, colours and kinds.
//! It travels with every mesh, template, weights file and export.

use serde::{Deserialize, Serialize};

/// What a class is: a part (an organ sub-structure) or the wall shared by two parts.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ClassKind {
    Part,
    /// The interface between two parts, given by their class ids (`a < b`).
    /// Wall faces are stored oriented outward of part `a` (pointing into `b`).
    Wall {
        a: u32,
        b: u32,
    },
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ClassInfo {
    /// ASCII identifier (`[A-Za-z0-9_]+`): used as glTF node name, OBJ group, STL file suffix.
    pub name: String,
    /// Linear RGB in [0, 1].
    pub colour: [f32; 3],
    pub kind: ClassKind,
    /// Whether the losses and metrics supervise this class.
    pub supervised: bool,
}

#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ClassTable {
    pub classes: Vec<ClassInfo>,
}

impl ClassTable {
    pub fn len(&self) -> usize {
        self.classes.len()
    }

    pub fn is_empty(&self) -> bool {
        self.classes.is_empty()
    }

    pub fn get(&self, id: u32) -> Option<&ClassInfo> {
        self.classes.get(id as usize)
    }

    pub fn id_of(&self, name: &str) -> Option<u32> {
        self.classes
            .iter()
            .position(|c| c.name == name)
            .map(|i| i as u32)
    }

    /// For every class of `self`: the class of `other` that is the same part (by name) or
    /// the same wall (between the parts of the same names), if `other` has it.
    pub fn matching(&self, other: &ClassTable) -> Vec<Option<u32>> {
        (0..self.classes.len() as u32)
            .map(|i| match self.classes[i as usize].kind {
                ClassKind::Part => other.id_of(&self.classes[i as usize].name),
                ClassKind::Wall { .. } => {
                    let [a, b] = self.wall_parts(i)?;
                    other.wall_between(other.id_of(a)?, other.id_of(b)?)
                }
            })
            .collect()
    }

    /// Ids of all part classes, in id order.
    pub fn parts(&self) -> impl Iterator<Item = u32> + '_ {
        self.ids_where(|c| c.kind == ClassKind::Part)
    }

    /// Ids of all wall classes, in id order.
    pub fn walls(&self) -> impl Iterator<Item = u32> + '_ {
        self.ids_where(|c| matches!(c.kind, ClassKind::Wall { .. }))
    }

    /// Ids of the walls that touch `part`.
    pub fn walls_of(&self, part: u32) -> impl Iterator<Item = u32> + '_ {
        self.ids_where(
            move |c| matches!(c.kind, ClassKind::Wall { a, b } if a == part || b == part),
        )
    }

    /// The wall class between parts `p` and `q` (either order), if the table has one.
    pub fn wall_between(&self, p: u32, q: u32) -> Option<u32> {
        let (a, b) = (p.min(q), p.max(q));
        self.ids_where(|c| c.kind == ClassKind::Wall { a, b })
            .next()
    }

    /// Names of the two parts of a wall class.
    pub fn wall_parts(&self, id: u32) -> Option<[&str; 2]> {
        match self.get(id)?.kind {
            ClassKind::Wall { a, b } => Some([&self.get(a)?.name, &self.get(b)?.name]),
            ClassKind::Part => None,
        }
    }

    fn ids_where(&self, keep: impl Fn(&ClassInfo) -> bool) -> impl Iterator<Item = u32> {
        let ids: Vec<u32> = (0..self.classes.len() as u32)
            .filter(|&i| keep(&self.classes[i as usize]))
            .collect();
        ids.into_iter()
    }

    /// Checks the table's own consistency: unique ASCII names, walls between two distinct,
    /// existing parts with `a < b`, at most one wall per pair.
    pub fn validate(&self) -> Result<(), String> {
        for (i, c) in self.classes.iter().enumerate() {
            if c.name.is_empty()
                || !c
                    .name
                    .bytes()
                    .all(|b| b.is_ascii_alphanumeric() || b == b'_')
            {
                return Err(format!(
                    "class {i}: name {:?} must be non-empty [A-Za-z0-9_]",
                    c.name
                ));
            }
            if self.classes[..i].iter().any(|o| o.name == c.name) {
                return Err(format!("class name {:?} is used twice", c.name));
            }
            if c.colour.iter().any(|v| !(0.0..=1.0).contains(v)) {
                return Err(format!(
                    "class {}: colour components must lie in [0, 1]",
                    c.name
                ));
            }
            if let ClassKind::Wall { a, b } = c.kind {
                let is_part = |p: u32| self.get(p).is_some_and(|x| x.kind == ClassKind::Part);
                if a >= b || !is_part(a) || !is_part(b) {
                    return Err(format!(
                        "wall {}: needs two distinct parts a < b, got {a}, {b}",
                        c.name
                    ));
                }
                if self.classes[..i].iter().any(|o| o.kind == c.kind) {
                    return Err(format!(
                        "wall {}: a second wall between the same parts",
                        c.name
                    ));
                }
            }
        }
        Ok(())
    }
}
