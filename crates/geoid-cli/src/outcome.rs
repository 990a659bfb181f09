//! What `geoid run` (and each run of `geoid demo`) prints once the library has done the work:
//! the consistency table on stdout, where the outputs are on stderr.

use std::path::Path;

use geoid_method::outcome::RunOutcome;

/// Prints `o`, a run into `out`.
pub fn print(o: &RunOutcome, out: &Path) {
    if let Some(s) = &o.shard {
        let name = s.stage.name();
        eprintln!(
            "{name}: {} of the shard's {} views computed, {} were there; merged by the next stage",
            s.computed,
            s.picked,
            s.picked - s.computed
        );
    }
    let Some(summary) = &o.summary else {
        eprintln!(
            "stage {} done in {}",
            o.only.map_or("run", |s| s.name()),
            out.display()
        );
        return;
    };
    println!(
        "{:<10} {:>12} {:>12} {:>9}",
        "modality", "unguided MAD", "guided MAD", "change"
    );
    for (m, r) in &summary.consistency {
        println!(
            "{m:<10} {:>12.5} {:>12.5} {:>8.1}%",
            r.unguided_mad, r.guided_mad, r.change_percent
        );
    }
    eprintln!(
        "outputs in {}: guided/, unguided/, consensus.safetensors, summary.json, report.html",
        out.display()
    );
}
