//! Tables and targets of the `places` suite (see [`super::places`]).

use super::places::{PlacesRunReport, QueryTiming};

/// The suite's Markdown tables.
pub fn table(runs: &[PlacesRunReport], timing: &[QueryTiming]) -> String {
    let mut t = String::from(
        "| design | places | words | scoring | held-out frames correct | panoramas correct | rearranged | threshold | control median best (rejected) | lowest place median best |\n|---|---:|---:|---|---:|---:|---|---:|---|---:|\n",
    );
    for r in runs {
        for s in &r.scorings {
            let controls: Vec<String> = s
                .controls
                .iter()
                .map(|(v, rej)| format!("{v:.3} ({})", if *rej { "yes" } else { "no" }))
                .collect();
            t.push_str(&format!(
                "| {} | {} | {} | {} | {:.1} % | {} of {} | {} | {:.3} | {} | {:.3} |\n",
                r.design,
                r.places,
                r.words,
                s.scoring,
                s.frame_accuracy_pct,
                s.panoramas_correct,
                s.panoramas,
                s.rearranged_recognized.map_or("—", |ok| if ok {
                    "recognized"
                } else {
                    "**missed**"
                }),
                s.threshold,
                controls.join(", "),
                s.lowest_place_score,
            ));
        }
    }
    t.push_str("\n| places | leaf query (µs) | hierarchical query (µs) |\n|---:|---:|---:|\n");
    for q in timing {
        t.push_str(&format!(
            "| {} | {:.1} | {:.1} |\n",
            q.places, q.leaf_us, q.hierarchical_us
        ));
    }
    t
}

/// The targets: ≥ 95 % of held-out observations with both scorings, the controls rejected,
/// the rearranged room recognized, a query under 1 ms with 100 places.
pub fn targets(runs: &[PlacesRunReport], timing: &[QueryTiming]) -> Vec<super::target::Target> {
    let target = |what: String, goal: &str, measured: String, passed: bool| super::target::Target {
        suite: "places".into(),
        what,
        target: goal.into(),
        measured,
        passed,
    };
    let mut out = Vec::new();
    for r in runs {
        for s in &r.scorings {
            let acc = s.frame_accuracy_pct;
            out.push(target(
                format!("{} {}: held-out observations", r.design, s.scoring),
                "≥ 95 % correct",
                format!("{acc:.1} %"),
                acc >= 95.0,
            ));
            let rejected = s.controls.iter().filter(|c| c.1).count();
            out.push(target(
                format!("{} {}: control panoramas", r.design, s.scoring),
                "rejected",
                format!("{rejected} of {}", s.controls.len()),
                rejected == s.controls.len(),
            ));
            if let Some(ok) = s.rearranged_recognized {
                out.push(target(
                    format!("{} {}: rearranged room", r.design, s.scoring),
                    "recognized",
                    if ok {
                        "recognized".into()
                    } else {
                        "not".into()
                    },
                    ok,
                ));
            }
        }
    }
    if let Some(q) = timing.iter().find(|q| q.places == 100) {
        let worst = q.leaf_us.max(q.hierarchical_us);
        out.push(target(
            "query time with 100 places".into(),
            "< 1 ms",
            format!("{worst:.1} µs"),
            worst < 1000.0,
        ));
    }
    out
}
