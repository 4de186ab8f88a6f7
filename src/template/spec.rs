//! The template spec: which parts exist, how their cells are placed and glued, which walls
//! exist and which are supervised. Data (JSON), so users can define new organs.

use serde::{Deserialize, Serialize};

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TemplateSpec {
    pub organ: String,
    #[serde(default)]
    pub description: String,
    pub parts: Vec<PartSpec>,
    pub cells: Vec<CellSpec>,
    /// Every pair of parts that touch must be listed, supervised or not.
    pub walls: Vec<WallSpec>,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PartSpec {
    pub name: String,
    pub colour: [f32; 3],
}

/// One rhombicuboctahedron (edge length 2), either at a free position or glued to an earlier
/// cell across one of that cell's 18 squares, and either one part or split in two.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CellSpec {
    pub name: String,
    /// Centre, in the template's construction frame (edge length 2).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub at: Option<[f64; 3]>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub glued_to: Option<Glue>,
    /// The part this cell is (exclusive with `split`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub part: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub split: Option<Split>,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Glue {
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
    pub normal: [f64; 3],
    pub positive: String,
    pub negative: String,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WallSpec {
    pub parts: [String; 2],
    pub supervised: bool,
    /// Defaults to `<a>_<b>`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub name: Option<String>,
    pub colour: [f32; 3],
}

/// The built-in organs.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Organ {
    Heart,
    Hippocampus,
    Lungs,
}

impl Organ {
    pub const ALL: [Organ; 3] = [Organ::Heart, Organ::Hippocampus, Organ::Lungs];

    pub fn name(self) -> &'static str {
        match self {
            Organ::Heart => "heart",
            Organ::Hippocampus => "hippocampus",
            Organ::Lungs => "lungs",
        }
    }

    pub fn spec_json(self) -> &'static str {
        match self {
            Organ::Heart => include_str!("presets/heart.json"),
            Organ::Hippocampus => include_str!("presets/hippocampus.json"),
            Organ::Lungs => include_str!("presets/lungs.json"),
        }
    }
}

impl std::str::FromStr for Organ {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        Organ::ALL
            .into_iter()
            .find(|o| o.name().eq_ignore_ascii_case(s))
            .ok_or_else(|| format!("unknown organ {s:?}: choose heart, hippocampus or lungs"))
    }
}
