//! The targets and the Markdown table of `asterism bench vision`.

use super::{OpRow, Spread, VisionReport};
use crate::bench::accuracy::target::Target;

fn target(what: String, goal: &str, measured: String, passed: bool) -> Target {
    Target {
        suite: "vision".into(),
        what,
        target: goal.into(),
        measured,
        passed,
    }
}

/// LED detection ≤ 0.5 ms per 640×480 frame and ≤ 2 × OpenCV's grey conversion of the same frame;
/// grey conversion, corners and every form of tracking no slower than OpenCV's.
pub(super) fn targets(rows: &[OpRow]) -> Vec<Target> {
    let mut out = Vec::new();
    let find = |op: &str, size: &str| rows.iter().find(|r| r.op == op && r.size == size);
    if let Some(r) = find("led_detection", "640x480") {
        let m = format!("{:.3} ms", r.asterism_ms);
        let passed = r.asterism_ms <= 0.5;
        out.push(target(
            "LED detection per 640×480 frame".into(),
            "≤ 0.5 ms",
            m,
            passed,
        ));
    }
    for size in ["640x480", "1280x960"] {
        let (Some(led), Some(grey)) = (find("led_detection", size), find("grey", size)) else {
            continue;
        };
        if let Some(g) = grey.opencv_ms {
            let k = led.asterism_ms / g;
            let m = format!("{:.3} ms = {k:.2} × {g:.3} ms", led.asterism_ms);
            out.push(target(
                format!("LED detection at {size} against OpenCV's grey conversion"),
                "≤ 2 × its time",
                m,
                k <= 2.0,
            ));
        }
    }
    for size in ["640x480", "1280x960"] {
        for op in [
            "grey",
            "corners",
            "tracking",
            "tracking_prebuilt",
            "tracking_per_frame",
        ] {
            let Some(r) = find(op, size) else { continue };
            let Some(ratio) = r.ratio else { continue };
            let est = if r.opencv_estimated {
                ", OpenCV estimated"
            } else {
                ""
            };
            let m = format!(
                "{:.3} vs {:.3} ms (×{ratio:.2}{est})",
                r.asterism_ms,
                r.opencv_ms.unwrap_or(f64::NAN)
            );
            out.push(target(
                format!("{op} at {size} against OpenCV"),
                "no slower (ratio ≥ 1)",
                m,
                ratio >= 1.0,
            ));
        }
    }
    out
}

fn cell(s: &Spread) -> String {
    format!("{:.3} ({:.3}–{:.3})", s.median_ms, s.p25_ms, s.p75_ms)
}

fn rows_table(rows: &[OpRow]) -> String {
    let mut t = String::from(
        "| operation | frame | Asterism ms (p25–p75) | OpenCV ms (p25–p75) | OpenCV ÷ Asterism |\n|---|---|---:|---:|---:|\n",
    );
    for row in rows {
        let est = if row.opencv_estimated { " (est.)" } else { "" };
        t.push_str(&format!(
            "| {} | {} | {} | {} | {} |\n",
            row.op,
            row.size,
            cell(&row.asterism),
            row.opencv
                .as_ref()
                .map_or("—".into(), |v| format!("{}{est}", cell(v))),
            row.ratio.map_or("—".into(), |v| format!("{v:.2}")),
        ));
    }
    t
}

/// The Markdown tables: the operations, the rows beside them, the targets.
pub fn table(r: &VisionReport) -> String {
    let mut t = rows_table(&r.rows);
    t.push_str("\nbeside them (OpenCV: its grey conversion; its LED + VO step + ORB):\n\n");
    t.push_str(&rows_table(&r.extra_rows));
    t.push_str("\n| target | goal | measured | met |\n|---|---|---|---|\n");
    for g in &r.targets {
        let met = if g.passed { "yes" } else { "**missed**" };
        t.push_str(&format!(
            "| {} | {} | {} | {met} |\n",
            g.what, g.target, g.measured
        ));
    }
    let core = r
        .core
        .map_or("not pinned".into(), |c| format!("both pinned to core {c}"));
    t.push_str(&format!(
        "\nmachine: {}; peer: {}; {core}; load average {} before, {} after\n",
        r.machine, r.peer, r.load.0, r.load.1
    ));
    t
}
