//! The class table: the one source of truth for class ids, names, colours and kinds.
//! It travels with every mesh, template, weights file and export.

use serde::{Deserialize, Serialize};

/// What a class is: a part (an organ sub-structure) or the wall shared by two parts.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ClassKind {
    /// An organ sub-structure (a heart chamber, a lung lobe): its faces are the part's outer
    /// surface, the surface it shares with no other part.
    Part,
    /// The interface between two parts, given by their class ids (`a < b`).
    /// Wall faces are stored oriented outward of part `a` (pointing into `b`), once, so both
    /// parts' closed surfaces index the very same triangles.
    Wall {
        /// The part the wall's faces point out of (the smaller class id).
        a: u32,
        /// The part the wall's faces point into (the larger class id).
        b: u32,
    },
}

/// One class of a labelled mesh: what it is called, how it is drawn, what it is.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ClassInfo {
    /// ASCII identifier (`[A-Za-z0-9_]+`): used as glTF node name, OBJ group, STL file suffix.
    pub name: String,
    /// Linear RGB in [0, 1].
    pub colour: [f32; 3],
    /// Part or wall (and which two parts).
    pub kind: ClassKind,
    /// Whether the losses and metrics supervise this class. A wall the training labels do not
    /// show consistently (the heart's atrial septum LA_RA, see its preset) stays in the mesh,
    /// unsupervised, so the parts still share it.
    pub supervised: bool,
}

/// The classes of a mesh, indexed by class id: parts first, then walls (see the crate's
/// conventions). Face labels, weights files and exports all refer to classes by this index.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ClassTable {
    /// Class `i` is `classes[i]`.
    pub classes: Vec<ClassInfo>,
}

/// Why a class table is inconsistent ([`ClassTable::validate`]).
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum ClassTableError {
    /// A name is empty or has a character outside `[A-Za-z0-9_]` (names become file suffixes
    /// and node names).
    #[error("class {index}: name {name:?} must be non-empty [A-Za-z0-9_]")]
    BadName {
        /// Class id.
        index: usize,
        /// The offending name.
        name: String,
    },
    /// Two classes have this name.
    #[error("class name {0:?} is used twice")]
    DuplicateName(String),
    /// The named class has a colour component outside [0, 1].
    #[error("class {0}: colour components must lie in [0, 1]")]
    Colour(String),
    /// The named wall does not join two distinct, existing parts `a < b`.
    #[error("wall {name}: needs two distinct parts a < b, got {a}, {b}")]
    WallParts {
        /// The wall's name.
        name: String,
        /// Its first part id as given.
        a: u32,
        /// Its second part id as given.
        b: u32,
    },
    /// The named wall joins the same two parts as an earlier wall.
    #[error("wall {0}: a second wall between the same parts")]
    DuplicateWall(String),
}

impl ClassTable {
    /// Number of classes (parts and walls).
    pub fn len(&self) -> usize {
        self.classes.len()
    }

    /// Whether the table has no class at all.
    pub fn is_empty(&self) -> bool {
        self.classes.is_empty()
    }

    /// The class with id `id`, if there is one.
    pub fn get(&self, id: u32) -> Option<&ClassInfo> {
        self.classes.get(id as usize)
    }

    /// The id of the class named `name` (names are unique in a valid table).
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
    pub fn validate(&self) -> Result<(), ClassTableError> {
        for (i, c) in self.classes.iter().enumerate() {
            if c.name.is_empty()
                || !c
                    .name
                    .bytes()
                    .all(|b| b.is_ascii_alphanumeric() || b == b'_')
            {
                return Err(ClassTableError::BadName {
                    index: i,
                    name: c.name.clone(),
                });
            }
            if self.classes[..i].iter().any(|o| o.name == c.name) {
                return Err(ClassTableError::DuplicateName(c.name.clone()));
            }
            if c.colour.iter().any(|v| !(0.0..=1.0).contains(v)) {
                return Err(ClassTableError::Colour(c.name.clone()));
            }
            if let ClassKind::Wall { a, b } = c.kind {
                let is_part = |p: u32| self.get(p).is_some_and(|x| x.kind == ClassKind::Part);
                if a >= b || !is_part(a) || !is_part(b) {
                    return Err(ClassTableError::WallParts {
                        name: c.name.clone(),
                        a,
                        b,
                    });
                }
                if self.classes[..i].iter().any(|o| o.kind == c.kind) {
                    return Err(ClassTableError::DuplicateWall(c.name.clone()));
                }
            }
        }
        Ok(())
    }
}
