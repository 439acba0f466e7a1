//! Tables and targets of the `places` suite (see [`super::places`]).

use super::places::{PlacesRunReport, QueryTiming};
use super::target::{Target, target};
use asterism_edge::vision::words::FeatureKind;

fn features(k: FeatureKind) -> &'static str {
    match k {
        FeatureKind::Binary => "binary",
        FeatureKind::Windows => "windows",
    }
}

/// The suite's Markdown tables: recognition per design, feature path and scoring; held-out frames
/// under each camera condition; query times.
pub fn table(runs: &[PlacesRunReport], timing: &[QueryTiming]) -> String {
    let mut t = String::from(
        "| design | features | per frame | words | scoring | held-out frames correct | panoramas correct | rearranged | threshold | control median best (rejected) | lowest place median best |\n|---|---|---:|---:|---|---:|---:|---|---:|---|---:|\n",
    );
    for r in runs {
        for s in &r.scorings {
            let controls: Vec<String> = s
                .controls
                .iter()
                .map(|(v, rej)| format!("{v:.3} ({})", if *rej { "yes" } else { "no" }))
                .collect();
            let rearranged = s
                .rearranged_recognized
                .map_or("—", |ok| if ok { "recognized" } else { "**missed**" });
            t.push_str(&format!(
                "| {} | {} | {:.0} | {} | {} | {:.1} % | {} of {} | {} | {:.3} | {} | {:.3} |\n",
                r.design,
                features(r.features),
                r.features_per_frame,
                r.words,
                s.scoring,
                s.frame_accuracy_pct,
                s.panoramas_correct,
                s.panoramas,
                rearranged,
                s.threshold,
                controls.join(", "),
                s.lowest_place_score,
            ));
        }
    }
    t.push('\n');
    t.push_str(&conditions_table(runs));
    t.push_str("\n| vocabulary | places | leaf query (µs) | hierarchical query (µs) |\n|---|---:|---:|---:|\n");
    for q in timing {
        t.push_str(&format!(
            "| {} | {} | {:.1} | {:.1} |\n",
            q.shape, q.places, q.leaf_us, q.hierarchical_us
        ));
    }
    t
}

/// Held-out frames recognized (%) under each camera condition, one row per design, path and
/// scoring.
fn conditions_table(runs: &[PlacesRunReport]) -> String {
    let Some(first) = runs.first().and_then(|r| r.scorings.first()) else {
        return String::new();
    };
    let names: Vec<&str> = first
        .conditions
        .iter()
        .map(|c| c.condition.as_str())
        .collect();
    let mut t = format!(
        "| design | features | scoring | {} |\n|---|---|---|{}\n",
        names.join(" | "),
        "---:|".repeat(names.len())
    );
    for r in runs {
        for s in &r.scorings {
            let cells: Vec<String> = s
                .conditions
                .iter()
                .map(|c| format!("{:.1} %", c.frame_accuracy_pct))
                .collect();
            t.push_str(&format!(
                "| {} | {} | {} | {} |\n",
                r.design,
                features(r.features),
                s.scoring,
                cells.join(" | ")
            ));
        }
    }
    t
}

/// The targets on the default (binary) feature path: ≥ 95 % of held-out frames with both
/// of the paper's scorings (L1 is reported beside them), the controls rejected, the rearranged room recognized, a query under 1 ms with 100
/// places and under 5 ms with 1,000.
pub fn targets(runs: &[PlacesRunReport], timing: &[QueryTiming]) -> Vec<Target> {
    let mut out = Vec::new();
    for r in runs.iter().filter(|r| r.features == FeatureKind::default()) {
        for s in r.scorings.iter().filter(|s| s.scoring != "l1") {
            let what =
                |w: &str| format!("{} {} {}: {w}", r.design, features(r.features), s.scoring);
            let acc = s.frame_accuracy_pct;
            out.push(target(
                "places",
                &what("held-out observations"),
                "≥ 95 % correct",
                format!("{acc:.1} %"),
                acc >= 95.0,
            ));
            let rejected = s.controls.iter().filter(|c| c.1).count();
            let all = rejected == s.controls.len();
            out.push(target(
                "places",
                &what("control panoramas"),
                "rejected",
                format!("{rejected} of {}", s.controls.len()),
                all,
            ));
            if let Some(ok) = s.rearranged_recognized {
                let m = if ok { "recognized" } else { "not" };
                out.push(target(
                    "places",
                    &what("rearranged room"),
                    "recognized",
                    m.into(),
                    ok,
                ));
            }
        }
    }
    for (places, limit_us) in [(100, 1000.0), (1000, 5000.0)] {
        for q in timing.iter().filter(|q| q.places == places) {
            let worst = q.leaf_us.max(q.hierarchical_us);
            out.push(target(
                "places",
                &format!("query time with {places} places ({})", q.shape),
                &format!("< {} ms", limit_us / 1000.0),
                format!("{worst:.1} µs"),
                worst < limit_us,
            ));
        }
    }
    out
}
