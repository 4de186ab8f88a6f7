//! Human-readable tables of a mesh's classes, quality and validity checks.

use printmesh::mesh::quality::QualityReport;
use printmesh::mesh::{ClassKind, LabeledMesh};

fn mark(ok: bool) -> &'static str {
    if ok { "ok" } else { "FAIL" }
}

pub fn print_quality(mesh: &LabeledMesh, r: &QualityReport) {
    println!();
    println!(
        "  {:<4} {:<14} {:<18} {:>8}  supervised",
        "id", "class", "kind", "faces"
    );
    for (id, c) in mesh.classes.classes.iter().enumerate() {
        let kind = match c.kind {
            ClassKind::Part => "part".to_string(),
            ClassKind::Wall { .. } => {
                let [a, b] = mesh.classes.wall_parts(id as u32).unwrap_or(["?", "?"]);
                format!("wall {a}|{b}")
            }
        };
        let supervised = if c.supervised { "yes" } else { "no" };
        println!(
            "  {id:<4} {:<14} {kind:<18} {:>8}  {supervised}",
            c.name, r.faces_per_class[id]
        );
    }
    println!();
    println!(
        "  vertices {}   faces {}   connected components {}",
        r.vertices, r.faces, r.components
    );
    println!(
        "  edge length mean {:.4}, CV {:.3}   min angle {:.1}°, mean per-face min angle {:.1}°",
        r.edge_length_mean, r.edge_length_cv, r.min_angle_deg, r.mean_min_angle_deg
    );
    println!();
    println!(
        "  {:<14} {:>8} {:>16} {:>9} {:>6} {:>12}",
        "closed part", "faces", "closed+oriented", "manifold", "euler", "volume"
    );
    for p in &r.parts {
        println!(
            "  {:<14} {:>8} {:>16} {:>9} {:>6} {:>12.5}",
            p.name,
            p.faces,
            mark(p.closed_and_oriented),
            mark(p.vertex_manifold),
            p.euler_characteristic,
            p.volume
        );
    }
    for w in &r.walls {
        println!(
            "  wall {:<14} shared by {} and {}: {}",
            w.name,
            w.parts[0],
            w.parts[1],
            mark(w.shared)
        );
    }
    println!(
        "  duplicated vertices {}: {}",
        r.duplicate_vertices,
        mark(r.duplicate_vertices == 0)
    );
    println!(
        "  self-intersecting face pairs {}: {}",
        r.self_intersecting_pairs,
        mark(r.self_intersecting_pairs == 0)
    );
    println!("  valid: {}", mark(r.is_valid()));
}

/// One line: each closed part's enclosed volume in mL (positions in world mm).
pub fn print_part_volumes(r: &QualityReport) {
    let volumes: Vec<String> = r
        .parts
        .iter()
        .map(|p| format!("{} {:.2} mL", p.name, p.volume / 1000.0))
        .collect();
    println!("  part volumes (world mm³ → mL): {}", volumes.join(", "));
}
