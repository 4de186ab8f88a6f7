//! The evaluation's tables: markdown shaped like the paper's (Tab. 1/4/5 surface agreement per
//! wall and part, Tab. 2 Dice per part, Tab. 3 topology) and CSV with every number.

use super::{Failure, Row};
use std::fmt::Write;

fn mean_std(values: &[f64]) -> Option<(f64, f64)> {
    if values.is_empty() {
        return None;
    }
    let n = values.len() as f64;
    let mean = values.iter().sum::<f64>() / n;
    let var = values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n;
    Some((mean, var.sqrt()))
}

fn cell(values: &[f64], scale: f64, digits: usize) -> String {
    match mean_std(values) {
        Some((m, s)) => format!("{:.digits$} ± {:.digits$}", m * scale, s * scale),
        None => "–".into(),
    }
}

fn methods(rows: &[Row]) -> Vec<&str> {
    let mut out: Vec<&str> = Vec::new();
    for r in rows {
        if !out.contains(&r.method.as_str()) {
            out.push(&r.method);
        }
    }
    out
}

/// Markdown tables over all rows (mean ± std over the cases each method reconstructed), and
/// the cases where a method found no organ.
pub fn markdown(rows: &[Row], failures: &[Failure], title: &str) -> String {
    let methods = methods(rows);
    fn of<'a>(rows: &'a [Row], m: &'a str) -> impl Iterator<Item = &'a Row> + 'a {
        rows.iter().filter(move |r| r.method == m)
    }
    let mut ids: Vec<&str> = rows.iter().map(|r| r.case.as_str()).collect();
    ids.extend(failures.iter().map(|f| f.case.as_str()));
    ids.sort_unstable();
    ids.dedup();
    let cases = ids.len();
    let mut s = String::new();
    if failures.is_empty() {
        let _ = writeln!(s, "# {title}\n\n{cases} cases; mean ± std over cases.\n");
    } else {
        let _ = writeln!(
            s,
            "# {title}\n\n{cases} cases; mean ± std over the cases each method reconstructed \
             (see \"Organ not found\" for the others).\n"
        );
        let _ = writeln!(
            s,
            "## Organ not found\n\nCases where the model's first pass found no organ, or a \
             region far from the organ's size in training: no mesh, so they are not in the \
             tables below.\n\n| method | cases | not found on | first message |\n|---|---|---|---|"
        );
        let mut failed: Vec<&str> = Vec::new();
        for f in failures {
            if !failed.contains(&f.method.as_str()) {
                failed.push(&f.method);
            }
        }
        for m in failed {
            let on: Vec<&Failure> = failures.iter().filter(|f| f.method == m).collect();
            let names: Vec<&str> = on.iter().map(|f| f.case.as_str()).collect();
            let _ = writeln!(
                s,
                "| {m} | {} of {cases} | {} | {} |",
                on.len(),
                names.join(", "),
                on[0].message.replace('|', "\\|")
            );
        }
        let _ = writeln!(s);
    }
    let Some(first) = rows.first() else {
        return s;
    };
    let classes = &first.metrics.classes;

    let _ = writeln!(
        s,
        "## Surface agreement per class (paper Tab. 1/4/5)\n\nChamfer ×1e-3 (squared distances, \
         coordinates normalised to [-1, 1]; lower is better) and normal consistency (higher is \
         better). A dash: the method has no such class.\n"
    );
    let mut header = "| class | kind |".to_string();
    let mut rule = "|---|---|".to_string();
    for m in &methods {
        let _ = write!(header, " {m} CD×1e-3 | {m} NC |");
        rule.push_str("---|---|");
    }
    let _ = writeln!(s, "{header}\n{rule}");
    for is_wall in [true, false] {
        for (c, info) in classes
            .iter()
            .enumerate()
            .filter(|(_, i)| i.is_wall == is_wall)
        {
            let _ = write!(
                s,
                "| {} | {} |",
                info.name,
                if is_wall { "wall" } else { "part" }
            );
            for &m in &methods {
                let ag: Vec<_> = of(rows, m)
                    .filter_map(|r| r.metrics.classes[c].agreement)
                    .collect();
                let cd: Vec<f64> = ag.iter().map(|a| a.chamfer).collect();
                let nc: Vec<f64> = ag.iter().map(|a| a.normal_consistency).collect();
                let _ = write!(s, " {} | {} |", cell(&cd, 1e3, 2), cell(&nc, 1.0, 3));
            }
            s.push('\n');
        }
    }

    let _ = writeln!(s, "\n## Dice per part (paper Tab. 2)\n");
    let parts: Vec<&str> = classes
        .iter()
        .filter(|c| !c.is_wall)
        .map(|c| c.name.as_str())
        .collect();
    let _ = writeln!(s, "| method | {} |", parts.join(" | "));
    let _ = writeln!(s, "|---|{}", "---|".repeat(parts.len()));
    for &m in &methods {
        let _ = write!(s, "| {m} |");
        for k in 0..parts.len() {
            let d: Vec<f64> = of(rows, m).filter_map(|r| r.metrics.dice[k]).collect();
            let _ = write!(s, " {} |", cell(&d, 1.0, 3));
        }
        s.push('\n');
    }

    let _ = writeln!(
        s,
        "\n## Topology (paper Tab. 3)\n\nIntersection volume: voxels inside two or more parts, % \
         of the voxels inside any part. Gaps: enclosed background cavities (26-connected background, the dual of the parts' \
         6-connectivity; count, and their volume as % of the parts' volume). Pockets: enclosed \
         components of the 6-connected background, i.e. the gaps plus grooves and slits between \
         parts that open to the outside only through a voxel edge or corner. Watertight: parts \
         whose closed surface is closed, oriented and manifold. Floaters: part pieces beyond \
         each part's largest.\n"
    );
    let _ = writeln!(
        s,
        "| method | intersection % | gaps | gap volume % | pockets | self-intersecting face pairs | cases with none | watertight parts | floaters | seconds |"
    );
    let _ = writeln!(s, "|---|---|---|---|---|---|---|---|---|---|");
    for &m in &methods {
        let r: Vec<&Row> = of(rows, m).collect();
        let f = |g: &dyn Fn(&Row) -> f64| r.iter().map(|x| g(x)).collect::<Vec<f64>>();
        let watertight: usize = r.iter().map(|x| x.metrics.watertight_parts).sum();
        let parts: usize = r.iter().map(|x| x.metrics.parts).sum();
        let clean = r
            .iter()
            .filter(|x| x.metrics.self_intersections == 0)
            .count();
        let _ = writeln!(
            s,
            "| {m} | {} | {} | {} | {} | {} | {clean}/{} | {watertight}/{parts} | {} | {} |",
            cell(&f(&|x| x.metrics.intersection_percent), 1.0, 3),
            cell(&f(&|x| x.metrics.gaps as f64), 1.0, 2),
            cell(&f(&|x| x.metrics.gap_percent), 1.0, 4),
            cell(&f(&|x| x.metrics.pockets as f64), 1.0, 2),
            cell(&f(&|x| x.metrics.self_intersections as f64), 1.0, 1),
            r.len(),
            cell(&f(&|x| x.metrics.floaters as f64), 1.0, 2),
            cell(&f(&|x| x.seconds), 1.0, 2),
        );
    }
    s
}

/// One CSV row per case, method and class (surface agreement), then per case and method
/// (Dice and topology) in a second table.
pub fn csv(rows: &[Row]) -> (String, String) {
    let mut classes = String::from("case,method,class,kind,chamfer,normal_consistency\n");
    let mut cases = String::new();
    if let Some(first) = rows.first() {
        let parts: Vec<String> = first
            .metrics
            .classes
            .iter()
            .filter(|c| !c.is_wall)
            .map(|c| format!("dice_{}", c.name))
            .collect();
        let _ = writeln!(
            cases,
            "case,method,{},intersection_percent,gaps,gap_percent,pockets,self_intersections,watertight_parts,parts,floaters,seconds",
            parts.join(",")
        );
    }
    for r in rows {
        let m = csv_field(&r.method);
        let case = csv_field(&r.case);
        for c in &r.metrics.classes {
            let (cd, nc) = match c.agreement {
                Some(a) => (
                    format!("{:e}", a.chamfer),
                    format!("{}", a.normal_consistency),
                ),
                None => (String::new(), String::new()),
            };
            let kind = if c.is_wall { "wall" } else { "part" };
            let name = csv_field(&c.name);
            let _ = writeln!(classes, "{case},{m},{name},{kind},{cd},{nc}");
        }
        let dice: Vec<String> = r
            .metrics
            .dice
            .iter()
            .map(|d| d.map(|v| v.to_string()).unwrap_or_default())
            .collect();
        let x = &r.metrics;
        let _ = writeln!(
            cases,
            "{case},{m},{},{},{},{},{},{},{},{},{},{:.3}",
            dice.join(","),
            x.intersection_percent,
            x.gaps,
            x.gap_percent,
            x.pockets,
            x.self_intersections,
            x.watertight_parts,
            x.parts,
            x.floaters,
            r.seconds
        );
    }
    (classes, cases)
}

/// `text` as one CSV field (RFC 4180): quoted, with its quotes doubled, when it holds a comma,
/// a quote or a line break — a method named "shipped (MR mix, 3,000 steps)" stays one column.
/// Three lines of quoting do not call for a CSV crate.
fn csv_field(text: &str) -> std::borrow::Cow<'_, str> {
    if text.contains([',', '"', '\n', '\r']) {
        format!("\"{}\"", text.replace('"', "\"\"")).into()
    } else {
        text.into()
    }
}

#[cfg(test)]
mod tests {
    use super::csv_field;

    #[test]
    fn csv_fields_with_commas_or_quotes_are_quoted() {
        assert_eq!(csv_field("printmesh"), "printmesh");
        assert_eq!(
            csv_field("shipped (MR mix, 3,000 steps)"),
            "\"shipped (MR mix, 3,000 steps)\""
        );
        assert_eq!(csv_field("the \"old\" one"), "\"the \"\"old\"\" one\"");
        assert_eq!(csv_field("two\nlines"), "\"two\nlines\"");
    }
}
