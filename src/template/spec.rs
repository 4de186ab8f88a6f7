//! The template spec: which parts exist, how their cells are placed and glued, which walls
//! exist and which are supervised. Data (JSON), so users can define new organs.

use serde::{Deserialize, Serialize};

/// A template, as data: src/template/presets/*.json are instances, and a user's own organ is
/// one more JSON file of this schema (unknown fields are refused, so a typo is an error).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TemplateSpec {
    /// The organ's name (`heart`, or any name for a user's own spec).
    pub organ: String,
    /// Free text: what the parts are and how the cells are arranged. Default empty.
    #[serde(default)]
    pub description: String,
    /// The parts, in class-id order (part k is class k, and label k + 1 in a label volume).
    pub parts: Vec<PartSpec>,
    /// The cells, each placed before the cells glued to it; one cell or half cell per part.
    pub cells: Vec<CellSpec>,
    /// Every pair of parts that touch must be listed, supervised or not.
    pub walls: Vec<WallSpec>,
}

/// One part of the organ.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PartSpec {
    /// Class name (`[A-Za-z0-9_]+`).
    pub name: String,
    /// Linear RGB in [0, 1].
    pub colour: [f32; 3],
}

/// One rhombicuboctahedron (edge length 2), either at a free position or glued to an earlier
/// cell across one of that cell's 18 squares, and either one part or split in two.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CellSpec {
    /// Unique name, for later cells to glue to.
    pub name: String,
    /// Centre, in the template's construction frame (edge length 2).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub at: Option<[f64; 3]>,
    /// Where to glue it instead (exclusive with `at`); with neither, the cell sits at the
    /// origin.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub glued_to: Option<Glue>,
    /// The part this cell is (exclusive with `split`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub part: Option<String>,
    /// The plane that cuts this cell into two parts (exclusive with `part`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub split: Option<Split>,
}

/// Gluing a cell to an earlier one: the two share one square face, which becomes a wall if
/// the cells are different parts.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Glue {
    /// Name of the earlier cell.
    pub cell: String,
    /// Normal of the square to glue across: an axis (e.g. [0, 0, 1]) or an edge diagonal
    /// with two non-zero unit components (e.g. [0, -1, 1]).
    pub direction: [i32; 3],
}

/// Cuts a cell through its centre by a plane; the two halves are two parts whose shared
/// cut face becomes their wall.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Split {
    /// Normal of the cutting plane (any non-zero length).
    pub normal: [f64; 3],
    /// The part on the side the normal points to.
    pub positive: String,
    /// The part on the other side.
    pub negative: String,
}

/// A wall between two parts. Every pair of parts whose cells touch needs one, so that no
/// interface is left unlabelled.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WallSpec {
    /// The two parts' names, in either order.
    pub parts: [String; 2],
    /// Whether losses and metrics use it (false where the training labels cannot locate it).
    pub supervised: bool,
    /// Class name; defaults to `<a>_<b>` (the parts in class-id order).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub name: Option<String>,
    /// Linear RGB in [0, 1].
    pub colour: [f32; 3],
}

/// The built-in organs.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Organ {
    /// Four chambers: LV, RV, LA, RA.
    Heart,
    /// One hippocampus: anterior (head) and posterior (body and tail).
    Hippocampus,
    /// Both lungs, five lobes: LR, MR, UR (right), LL, UL (left).
    Lungs,
}

/// A name [`Organ`]'s `FromStr` does not know.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("unknown organ {0:?}: choose heart, hippocampus or lungs")]
pub struct UnknownOrgan(pub String);

impl Organ {
    /// Every built-in organ.
    pub const ALL: [Organ; 3] = [Organ::Heart, Organ::Hippocampus, Organ::Lungs];

    /// Lower-case name, as the CLI and file names spell it.
    pub fn name(self) -> &'static str {
        match self {
            Organ::Heart => "heart",
            Organ::Hippocampus => "hippocampus",
            Organ::Lungs => "lungs",
        }
    }

    /// Whether the template is one organ of a left-right pair (the hippocampus: a scan of the
    /// whole head holds two, and `reconstruct --side` says which to take). The lungs' template
    /// holds both lungs.
    pub fn one_of_a_pair(self) -> bool {
        matches!(self, Organ::Hippocampus)
    }

    /// The built-in template spec (JSON text, embedded in the binary).
    pub fn spec_json(self) -> &'static str {
        match self {
            Organ::Heart => include_str!("presets/heart.json"),
            Organ::Hippocampus => include_str!("presets/hippocampus.json"),
            Organ::Lungs => include_str!("presets/lungs.json"),
        }
    }
}

impl std::str::FromStr for Organ {
    type Err = UnknownOrgan;
    /// The organ of that name, ignoring case.
    fn from_str(s: &str) -> Result<Self, UnknownOrgan> {
        Organ::ALL
            .into_iter()
            .find(|o| o.name().eq_ignore_ascii_case(s))
            .ok_or_else(|| UnknownOrgan(s.to_string()))
    }
}
