//! `report.md` of a problem that is not the suspension (an external model): what was run, the
//! failed evaluations by reason, and the front as a table under the problem's own names, with the
//! chosen design (`--pick`: the knee, or the least first or second objective) marked.

use super::files::FrontDocument;
use super::pick::{Pick, pick};

/// Rows of the front table at most (the rest are in `front.csv`).
const MAX_ROWS: usize = 200;

/// A number as the files hold it (the shortest text that reads back to the same bits).
fn cell(x: f64) -> String {
    x.to_string()
}

/// The report of one run from its `front.json`.
pub fn report(document: &FrontDocument, how: Pick) -> anyhow::Result<String> {
    let designs = document.designs()?;
    let mut out = format!("# {}: results\n\n", document.problem);
    let failed: u64 = document.failed_evaluations.values().sum();
    out.push_str(&format!(
        "Seed {}, population {}, {} generations, {} evaluations ({failed} failed). Variables: {}. Objectives (minimised): {}. Constraints (g <= 0): {}.\n\n",
        document.seed,
        document.pop_size,
        document.generations,
        document.evaluations,
        document.variables.join(", "),
        document.objectives.join(", "),
        if document.constraints.is_empty() { "none".to_string() } else { document.constraints.join(", ") },
    ));
    if document.stopped_early {
        out.push_str("The run was stopped before its last generation.\n\n");
    }
    if failed > 0 {
        out.push_str("## Failed evaluations\n\n| reason | count |\n|---|---|\n");
        for (reason, count) in &document.failed_evaluations {
            out.push_str(&format!("| {} | {count} |\n", reason.replace('|', "\\|")));
        }
        out.push('\n');
    }
    let objectives: Vec<Vec<f64>> = designs.iter().map(|d| d.objectives.clone()).collect();
    let chosen = if document.objectives.len() >= 2 { pick(&objectives, how) } else { None };
    out.push_str(&format!("## Front: {} feasible non-dominated designs\n\n", designs.len()));
    if let Some(i) = chosen {
        let how = match how {
            Pick::Knee => "the knee".to_string(),
            Pick::MinSeat => format!("the least {}", document.objectives[0]),
            Pick::MinRoll => format!("the least {}", document.objectives[1]),
        };
        out.push_str(&format!("The chosen design ({how}) is row {} (marked *).\n\n", i + 1));
    }
    let names: Vec<&String> =
        document.variables.iter().chain(&document.objectives).chain(&document.constraints).collect();
    out.push_str(&format!("| # | {} |\n", names.iter().map(|n| n.as_str()).collect::<Vec<_>>().join(" | ")));
    out.push_str(&format!("|---|{}\n", "---|".repeat(names.len())));
    for (i, d) in designs.iter().enumerate().take(MAX_ROWS) {
        let mark = if chosen == Some(i) { "*" } else { "" };
        let values: Vec<String> = d.x.iter().chain(&d.objectives).chain(&d.constraints).map(|&v| cell(v)).collect();
        out.push_str(&format!("| {}{mark} | {} |\n", i + 1, values.join(" | ")));
    }
    if designs.len() > MAX_ROWS {
        out.push_str(&format!("\n{} more designs in front.csv.\n", designs.len() - MAX_ROWS));
    }
    Ok(out)
}
