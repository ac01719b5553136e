//! `twip reproduce`: the thesis's analysis (chapters 2–5) recomputed as a table of claims, and
//! the figures as SVG files.

use std::path::Path;
use twip_design::thesis::claims;
use twip_model::Params;

pub fn reproduce(params: Option<&Path>, json: bool, out: Option<&Path>) -> Result<bool, String> {
    let p = match params {
        Some(f) => Params::load(f).map_err(|e| e.to_string())?,
        None => Params::thesis(),
    };
    let dt = 1e-3;
    let list = claims(&p, dt).map_err(|e| e.to_string())?;
    let figures = match out {
        Some(dir) => twip_figures::thesis::write_all(&p, dt, dir)?,
        None => vec![],
    };
    if json {
        println!(
            "{}",
            serde_json::to_string_pretty(&list).expect("claims serialise")
        );
    } else {
        println!(
            "twip reproduce — the analysis of chapters 2–5 of the thesis, recomputed ({} of {} agree)",
            list.iter().filter(|c| c.agrees).count(),
            list.len()
        );
        println!(
            "pulse test: 1 N·m on the body for 0.4 s from t = 0.5 s (the thesis's \"1 radian, 0.4 s\" push)"
        );
        for c in &list {
            println!();
            println!(
                "{} {}  — {}",
                if c.agrees { "✓" } else { "✗" },
                c.id,
                c.claim
            );
            println!("    thesis:   {}", c.thesis);
            println!("    ours:     {}", c.ours);
            println!("    evidence: {}", c.evidence);
        }
        if let Some(dir) = out {
            println!();
            println!("{} figures written to {}", figures.len(), dir.display());
        }
    }
    Ok(true)
}
