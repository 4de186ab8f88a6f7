//! The class table: the one source of truth for class ids, names, colours and kinds.
//! It travels with every mesh, template, weights file and export.

use crate::limits::{self, LimitExceeded};
use serde::{Deserialize, Serialize};
use std::collections::{HashMap, HashSet};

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
    /// More classes, parts or walls than [`crate::limits`] allows.
    #[error(transparent)]
    Limit(#[from] LimitExceeded),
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
        // Maps, not scans: linear in both tables' sizes.
        let ids: HashMap<&str, u32> = other.named_ids().collect();
        let mut walls: HashMap<(u32, u32), u32> = HashMap::new();
        for (w, c) in other.classes.iter().enumerate() {
            if let ClassKind::Wall { a, b } = c.kind {
                walls.entry((a, b)).or_insert(w as u32);
            }
        }
        (0..self.classes.len() as u32)
            .map(|i| match self.classes[i as usize].kind {
                ClassKind::Part => ids.get(self.classes[i as usize].name.as_str()).copied(),
                ClassKind::Wall { .. } => {
                    let [a, b] = self.wall_parts(i)?.map(|n| ids.get(n).copied());
                    let (a, b) = (a?, b?);
                    walls.get(&(a.min(b), a.max(b))).copied()
                }
            })
            .collect()
    }

    /// (name, id) of every class, first id of a name kept (names are unique when valid).
    fn named_ids(&self) -> impl Iterator<Item = (&str, u32)> {
        let mut seen = HashSet::new();
        self.classes
            .iter()
            .enumerate()
            .filter(move |(_, c)| seen.insert(c.name.as_str()))
            .map(|(i, c)| (c.name.as_str(), i as u32))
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

    /// Checks the table's own consistency: at most [`limits::MAX_PARTS`] parts and
    /// [`limits::MAX_WALLS`] walls, unique ASCII names, walls between two distinct, existing
    /// parts with `a < b`, at most one wall per pair. Linear time (hash sets), and the counts
    /// are capped before anything else, so a hostile table is refused at once.
    pub fn validate(&self) -> Result<(), ClassTableError> {
        limits::MAX_CLASSES.check("classes in the class table", self.classes.len())?;
        let parts = self.parts_count();
        limits::MAX_PARTS.check("parts in the class table", parts)?;
        limits::MAX_WALLS.check("walls in the class table", self.classes.len() - parts)?;
        let mut names: HashSet<&str> = HashSet::with_capacity(self.classes.len());
        let mut pairs: HashSet<(u32, u32)> = HashSet::new();
        for (i, c) in self.classes.iter().enumerate() {
            if !is_class_name(&c.name) {
                return Err(ClassTableError::BadName {
                    index: i,
                    name: c.name.clone(),
                });
            }
            if !names.insert(&c.name) {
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
                if !pairs.insert((a, b)) {
                    return Err(ClassTableError::DuplicateWall(c.name.clone()));
                }
            }
        }
        Ok(())
    }

    fn parts_count(&self) -> usize {
        self.classes
            .iter()
            .filter(|c| c.kind == ClassKind::Part)
            .count()
    }
}

/// Whether `name` is a valid class name: non-empty `[A-Za-z0-9_]` (names become file
/// suffixes, glTF node names and OBJ groups).
pub fn is_class_name(name: &str) -> bool {
    !name.is_empty() && name.bytes().all(|b| b.is_ascii_alphanumeric() || b == b'_')
}

#[cfg(test)]
mod tests {
    use super::*;

    fn part(name: String) -> ClassInfo {
        ClassInfo {
            name,
            colour: [0.5; 3],
            kind: ClassKind::Part,
            supervised: true,
        }
    }

    fn wall(name: &str, a: u32, b: u32) -> ClassInfo {
        ClassInfo {
            kind: ClassKind::Wall { a, b },
            ..part(name.into())
        }
    }

    #[test]
    fn huge_tables_are_refused_by_the_cap_before_the_per_class_checks() {
        let table = ClassTable {
            classes: (0..300_000).map(|i| part(format!("p{i}"))).collect(),
        };
        let err = table.validate().unwrap_err();
        assert!(
            matches!(&err, ClassTableError::Limit(e) if e.limit == limits::MAX_CLASSES),
            "{err}"
        );
        assert_eq!(
            err.to_string(),
            "classes in the class table is 300000, the limit is 4351 \
             (printmesh::limits::MAX_CLASSES)"
        );
        let table = ClassTable {
            classes: (0..300).map(|i| part(format!("p{i}"))).collect(),
        };
        assert!(
            matches!(table.validate(), Err(ClassTableError::Limit(e)) if e.limit == limits::MAX_PARTS)
        );
    }

    #[test]
    fn duplicates_are_found_at_any_distance() {
        let mut classes: Vec<ClassInfo> = (0..255).map(|i| part(format!("p{i}"))).collect();
        classes.push(wall("w", 0, 254));
        classes.push(wall("v", 3, 4));
        let table = ClassTable {
            classes: classes.clone(),
        };
        assert_eq!(table.validate(), Ok(()));
        assert_eq!(
            table.matching(&table),
            (0..257).map(Some).collect::<Vec<_>>()
        );
        let mut dup = classes.clone();
        dup.push(wall("u", 0, 254));
        assert_eq!(
            ClassTable { classes: dup }.validate(),
            Err(ClassTableError::DuplicateWall("u".into()))
        );
        let mut dup = classes.clone();
        dup.push(wall("p0", 5, 6));
        assert_eq!(
            ClassTable { classes: dup }.validate(),
            Err(ClassTableError::DuplicateName("p0".into()))
        );
        let mut bad = classes;
        bad.push(wall("x", 4, 255));
        assert!(matches!(
            ClassTable { classes: bad }.validate(),
            Err(ClassTableError::WallParts { a: 4, b: 255, .. })
        ));
    }
}
