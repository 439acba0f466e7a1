//! Tables and targets of the `places` suite (see [`super::places`]).

use super::places::real::RealReport;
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

/// The real-frame table: one row per feature path, scoring and decision, the OpenCV peer's among
/// them.
pub fn real_table(r: &RealReport) -> String {
    if let Some(why) = &r.skipped {
        return format!("{}: skipped ({why})\n", r.dataset);
    }
    let mut t = format!(
        "{}: {} reference frames (each a place), {} queries\n\n| features | scoring | decision | per frame | recall@1 | wrong | unknown | precision | feature ms/frame | query ms |\n|---|---|---|---:|---:|---:|---:|---:|---:|---:|\n",
        r.dataset, r.references, r.queries
    );
    for row in &r.rows {
        if let Some(e) = &row.error {
            t.push_str(&format!(
                "| {} | {} | {} | — | refused: {} | | | | | |\n",
                row.features,
                row.scoring,
                row.decision,
                e.replace('|', "/")
            ));
            continue;
        }
        t.push_str(&format!(
            "| {} | {} | {} | {:.0} | {}/{} | {} | {} | {:.1} % | {:.2} | {:.3} |\n",
            row.features,
            row.scoring,
            row.decision,
            row.features_per_frame,
            row.correct,
            row.queries,
            row.wrong,
            row.unknown,
            row.precision_pct,
            row.feature_ms,
            row.query_ms,
        ));
    }
    t
}

/// The real-frame targets on the default feature path, best scoring of each: a single frame
/// recalls ≥ 75 of 111 with ≤ 3 wrong; the server's default sequence ≥ 105 of 111.
pub fn real_targets(r: &RealReport) -> Vec<Target> {
    let single = r
        .rows
        .iter()
        .filter(|row| row.error.is_none() && row.features == features(FeatureKind::default()))
        .filter(|row| row.decision == "single frame")
        .max_by_key(|row| (row.correct, std::cmp::Reverse(row.wrong)));
    let mut out = Vec::new();
    if r.skipped.is_some() {
        return out;
    }
    let need = |n: usize| (n * 75).div_ceil(111);
    match single {
        Some(row) => out.push(target(
            "places",
            &format!(
                "{} binary {} single frame: recall@1",
                r.dataset, row.scoring
            ),
            &format!("≥ {}/{} with ≤ 3 wrong", need(row.queries), row.queries),
            format!("{}/{}, {} wrong", row.correct, row.queries, row.wrong),
            row.correct >= need(row.queries) && row.wrong <= 3,
        )),
        None => out.push(target(
            "places",
            &format!("{} binary single frame: recall@1", r.dataset),
            "≥ 75/111 with ≤ 3 wrong",
            "refused".into(),
            false,
        )),
    }
    let default = format!(
        "sequence of {}",
        asterism_localize::places::RecognizerParams::default().sequence_frames
    );
    let sequence = r
        .rows
        .iter()
        .filter(|row| row.error.is_none() && row.features == features(FeatureKind::default()))
        .filter(|row| row.decision == default)
        .max_by_key(|row| (row.correct, std::cmp::Reverse(row.wrong)));
    if let Some(row) = sequence {
        let need = (row.queries * 105).div_ceil(111);
        out.push(target(
            "places",
            &format!(
                "{} binary {} {}: recall@1",
                r.dataset, row.scoring, row.decision
            ),
            &format!("≥ {need}/{}", row.queries),
            format!("{}/{}, {} wrong", row.correct, row.queries, row.wrong),
            row.correct >= need,
        ));
    }
    out
}
