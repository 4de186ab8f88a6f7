//! Writing a labelled mesh to the file formats that viewers, slicers and simulation tools read.
//!
//! [`export`] is pure and in-memory so the browser build can offer the same downloads as the
//! CLI; [`write_export`] (native only) puts the bytes on disk atomically. Every format keeps the
//! shared wall vertices shared and carries the class labels in its own idiom (glTF nodes, OBJ
//! groups, PLY/VTK per-face `class_id`), except STL, which has no labels and so gets one closed
//! surface per part.

use super::{ClassKind, ClassTable, LabeledMesh, MeshError};
use std::fmt;
use std::path::{Path, PathBuf};

mod glb;
mod obj;
mod ply;
mod stl;
mod vtk;

#[cfg(not(target_arch = "wasm32"))]
mod files;
#[cfg(not(target_arch = "wasm32"))]
pub use files::write_export;

/// The mesh file formats printmesh writes.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum MeshFormat {
    /// Binary glTF 2.0: one node per class, for web viewers and Blender.
    Glb,
    /// Wavefront OBJ: one group per class.
    Obj,
    /// Binary little-endian PLY with a per-face `class_id`.
    Ply,
    /// Legacy ASCII VTK polydata with `class_id` cell data (ParaView, 3D Slicer).
    Vtk,
    /// Binary STL, one file per part (3D printing, meshers that want closed solids).
    Stl,
}

impl MeshFormat {
    /// Every format, in the order they are listed to users.
    pub const ALL: [MeshFormat; 5] = [Self::Glb, Self::Obj, Self::Ply, Self::Vtk, Self::Stl];

    /// Picks the format from the file extension, ignoring case.
    pub fn from_path(path: &Path) -> Result<Self, ExportError> {
        let extension = path
            .extension()
            .map(|e| e.to_string_lossy().into_owned())
            .unwrap_or_default();
        Self::from_extension(&extension).ok_or_else(|| ExportError::UnsupportedExtension {
            path: path.to_path_buf(),
            extension,
        })
    }

    /// The format of an extension (without the dot), ignoring case.
    pub fn from_extension(extension: &str) -> Option<Self> {
        Self::ALL
            .into_iter()
            .find(|f| f.extension().eq_ignore_ascii_case(extension))
    }

    /// The canonical file extension, lower case and without the dot (as `Path::extension` gives it).
    pub fn extension(self) -> &'static str {
        match self {
            Self::Glb => "glb",
            Self::Obj => "obj",
            Self::Ply => "ply",
            Self::Vtk => "vtk",
            Self::Stl => "stl",
        }
    }

    /// Human-readable list of the supported extensions, for error messages and `--help`.
    pub fn supported_list() -> String {
        Self::ALL.map(|f| format!(".{}", f.extension())).join(", ")
    }
}

impl fmt::Display for MeshFormat {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Self::Glb => "glTF binary (.glb)",
            Self::Obj => "Wavefront OBJ (.obj)",
            Self::Ply => "PLY (.ply)",
            Self::Vtk => "legacy VTK (.vtk)",
            Self::Stl => "binary STL (.stl)",
        })
    }
}

/// One file of an export. `suffix` is appended to the output's file stem: "" for the main file,
/// "_LV" etc. for the per-part STL files.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ExportFile {
    /// Appended to the output's file stem ("" or "_<part>").
    pub suffix: String,
    /// The file's complete contents.
    pub bytes: Vec<u8>,
}

impl ExportFile {
    /// A single file written under the given path itself (no suffix).
    pub fn whole(bytes: Vec<u8>) -> Self {
        Self {
            suffix: String::new(),
            bytes,
        }
    }
}

/// Why a mesh could not be exported or written.
#[derive(Debug, thiserror::Error)]
pub enum ExportError {
    /// The output path's extension names no format printmesh writes.
    #[error(
        "cannot tell the mesh format of {}: {}; use one of {}",
        path.display(),
        describe_extension(extension),
        MeshFormat::supported_list()
    )]
    UnsupportedExtension {
        /// The output path.
        path: PathBuf,
        /// Its extension ("" when it has none).
        extension: String,
    },
    /// A target file exists and overwriting was not asked for.
    #[error("{} already exists; pass --force to overwrite it", path.display())]
    Exists {
        /// The existing file.
        path: PathBuf,
    },
    /// Writing or renaming a file failed.
    #[error("cannot write {}: {source}", path.display())]
    Io {
        /// The file being written.
        path: PathBuf,
        /// The operating system's error.
        source: std::io::Error,
    },
    /// The format cannot hold this many vertices, faces or bytes.
    #[error("the mesh is too large for {format}: {detail}")]
    TooLarge {
        /// The format.
        format: MeshFormat,
        /// What is over which limit.
        detail: String,
    },
    /// The mesh fails [`LabeledMesh::validate`].
    #[error("cannot export an invalid mesh: {0}")]
    InvalidMesh(#[from] MeshError),
    /// Two files of one export would get the same name.
    #[error("two export files would both get the suffix {suffix:?}")]
    DuplicateSuffix {
        /// The suffix they share.
        suffix: String,
    },
    /// The output path ends in no file name (`/`, `..`).
    #[error("cannot write the output path {}: it names no file", path.display())]
    NoFileName {
        /// The output path.
        path: PathBuf,
    },
    /// An encoder failed (a bug, not a property of the mesh).
    #[error("internal error while encoding {format}: {detail}")]
    Encode {
        /// The format.
        format: MeshFormat,
        /// The encoder's message.
        detail: String,
    },
}

fn describe_extension(extension: &str) -> String {
    if extension.is_empty() {
        "it has no file extension".into()
    } else {
        format!("extension .{extension} is not supported")
    }
}

/// Encodes `mesh` in `format`: one file for every format except STL (one per part). The mesh is
/// validated first, so the writers can trust every index and label.
pub fn export(mesh: &LabeledMesh, format: MeshFormat) -> Result<Vec<ExportFile>, ExportError> {
    mesh.validate()?;
    match format {
        MeshFormat::Glb => glb::write(mesh).map(|b| vec![ExportFile::whole(b)]),
        MeshFormat::Obj => obj::write(mesh).map(|b| vec![ExportFile::whole(b)]),
        MeshFormat::Ply => ply::write(mesh).map(|b| vec![ExportFile::whole(b)]),
        MeshFormat::Vtk => vtk::write(mesh).map(|b| vec![ExportFile::whole(b)]),
        MeshFormat::Stl => stl::write(mesh),
    }
}

/// "part" or "wall", the word every format uses for a class kind.
fn kind_word(kind: ClassKind) -> &'static str {
    match kind {
        ClassKind::Part => "part",
        ClassKind::Wall { .. } => "wall",
    }
}

/// One line per class, `<id> <name> <part|wall> [partA partB]`, for the formats whose only
/// place for metadata is a comment.
fn class_lines(classes: &ClassTable) -> Vec<String> {
    classes
        .classes
        .iter()
        .enumerate()
        .map(|(id, c)| {
            let mut line = format!("{id} {} {}", c.name, kind_word(c.kind));
            if let Some([a, b]) = classes.wall_parts(id as u32) {
                line.push_str(&format!(" {a} {b}"));
            }
            line
        })
        .collect()
}

/// Each class's triangles, in mesh order: the grouping GLB and OBJ write, made in one pass.
fn triangles_by_class(mesh: &LabeledMesh) -> Vec<Vec<[u32; 3]>> {
    let mut groups = vec![Vec::new(); mesh.classes.len()];
    for (&t, &c) in mesh.triangles.iter().zip(&mesh.face_class) {
        if let Some(group) = groups.get_mut(c as usize) {
            group.push(t);
        }
    }
    groups
}

/// Fails with [`ExportError::TooLarge`] when `count` exceeds `max`.
fn check_count(format: MeshFormat, what: &str, count: u64, max: u64) -> Result<(), ExportError> {
    if count > max {
        return Err(ExportError::TooLarge {
            format,
            detail: format!("{count} {what}, at most {max} allowed"),
        });
    }
    Ok(())
}

/// Maps a formatter failure (never expected when writing into a `String`) to an error value.
fn encode_error(format: MeshFormat) -> impl Fn(fmt::Error) -> ExportError {
    move |_| ExportError::Encode {
        format,
        detail: "text formatting failed".into(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::test_meshes::two_tets;

    #[test]
    fn format_from_extension_ignores_case() {
        for (name, format) in [
            ("a.glb", MeshFormat::Glb),
            ("dir/b.OBJ", MeshFormat::Obj),
            ("c.Ply", MeshFormat::Ply),
            ("d.vtk", MeshFormat::Vtk),
            ("/x/y.z/e.STL", MeshFormat::Stl),
        ] {
            assert_eq!(
                MeshFormat::from_path(Path::new(name)).unwrap(),
                format,
                "{name}"
            );
        }
        for f in MeshFormat::ALL {
            let path = PathBuf::from(format!("m.{}", f.extension()));
            assert_eq!(MeshFormat::from_path(&path).unwrap(), f);
        }
    }

    #[test]
    fn unsupported_extensions_are_named_with_the_supported_ones() {
        let err = MeshFormat::from_path(Path::new("heart.gltf")).unwrap_err();
        let msg = err.to_string();
        assert!(
            msg.contains(".gltf") && msg.contains(".glb, .obj, .ply, .vtk, .stl"),
            "{msg}"
        );
        let msg = MeshFormat::from_path(Path::new("heart"))
            .unwrap_err()
            .to_string();
        assert!(
            msg.contains("no file extension") && msg.contains(".stl"),
            "{msg}"
        );
        assert!(MeshFormat::from_path(Path::new("glb")).is_err());
        assert!(MeshFormat::from_path(Path::new("a.glb.gz")).is_err());
    }

    #[test]
    fn invalid_meshes_are_refused_by_every_format() {
        let mut bad = two_tets();
        bad.triangles[2] = [0, 1, 99];
        for f in MeshFormat::ALL {
            let err = export(&bad, f).unwrap_err();
            assert!(
                matches!(
                    err,
                    ExportError::InvalidMesh(MeshError::VertexOutOfRange { .. })
                ),
                "{f}: {err}"
            );
        }
    }

    #[test]
    fn empty_mesh_exports_without_error() {
        let m = LabeledMesh::new(Vec::new(), Vec::new(), Vec::new(), two_tets().classes).unwrap();
        for f in MeshFormat::ALL {
            let files = export(&m, f).unwrap();
            if f == MeshFormat::Stl {
                assert!(files.is_empty());
            } else {
                assert_eq!(files.len(), 1);
                assert!(!files[0].bytes.is_empty());
            }
        }
    }

    #[test]
    fn counts_over_a_format_limit_are_errors() {
        assert!(
            check_count(
                MeshFormat::Glb,
                "vertices",
                u64::from(u32::MAX),
                u64::from(u32::MAX)
            )
            .is_ok()
        );
        let err = check_count(
            MeshFormat::Glb,
            "vertices",
            u64::from(u32::MAX) + 1,
            u64::from(u32::MAX),
        )
        .unwrap_err();
        assert!(matches!(
            err,
            ExportError::TooLarge {
                format: MeshFormat::Glb,
                ..
            }
        ));
        assert!(
            err.to_string()
                .contains("4294967296 vertices, at most 4294967295"),
            "{err}"
        );
    }

    #[test]
    fn class_lines_name_wall_parts() {
        assert_eq!(
            class_lines(&two_tets().classes),
            vec!["0 A part", "1 B part", "2 A_B wall A B"]
        );
    }
}
