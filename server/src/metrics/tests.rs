use std::time::Duration;

use super::*;

/// The sample lines of an exposition (no comments).
fn samples(text: &str) -> Vec<&str> {
    text.lines().filter(|l| !l.starts_with('#')).collect()
}

#[test]
fn counters_and_labels_render_in_the_openmetrics_format() {
    let m = Metrics::new();
    m.observations_received.inc_by(3);
    m.refused("out_of_order");
    m.refused("out_of_order");
    m.applied(&m.robot_counter("amr-1"), Duration::from_micros(120));
    let text = m.render();
    let lines = samples(&text);
    assert!(
        lines.contains(&"asterism_observations_received_total 3"),
        "{text}"
    );
    assert!(
        lines.contains(&"asterism_observations_applied_total 1"),
        "{text}"
    );
    assert!(
        lines.contains(&r#"asterism_observations_refused_total{reason="out_of_order"} 2"#),
        "{text}"
    );
    assert!(lines.contains(&r#"asterism_robot_observations_total{robot="amr-1"} 1"#));
    // 120 µs falls in the bucket of 200 µs (50, 100, 200, …) and every larger one.
    assert!(
        lines.contains(&r#"asterism_observation_publish_latency_seconds_bucket{le="0.0001"} 0"#)
    );
    assert!(
        lines.contains(&r#"asterism_observation_publish_latency_seconds_bucket{le="0.0002"} 1"#)
    );
    assert!(lines.contains(&"asterism_observation_publish_latency_seconds_count 1"));
    assert!(text.contains("# TYPE asterism_observations_refused counter"));
    assert!(text.ends_with("# EOF\n"));
}

#[test]
fn a_tally_adds_by_outcome_and_a_removed_robot_leaves_no_series() {
    let m = Metrics::new();
    m.add(&Tally {
        fixes_accepted: 4,
        fixes_gated: 1,
        ambiguous: 2,
        relocalizations: 1,
        places_new: 1,
        ..Tally::default()
    });
    m.applied(&m.robot_counter("gone"), Duration::ZERO);
    m.robot_removed("gone");
    let text = m.render();
    let lines = samples(&text);
    assert!(
        lines.contains(&r#"asterism_landmark_fixes_total{reason="accepted"} 4"#),
        "{text}"
    );
    assert!(lines.contains(&r#"asterism_landmark_fixes_total{reason="gated"} 1"#));
    assert!(
        lines.contains(
            &r#"asterism_misidentification_refusals_total{reason="ambiguous_signature"} 2"#
        )
    );
    assert!(lines.contains(&"asterism_relocalizations_total 1"));
    assert!(lines.contains(&r#"asterism_place_decisions_total{reason="probable_new_place"} 1"#));
    assert!(!text.contains(r#"robot="gone""#), "{text}");
    // Zero counts make no labelled series.
    assert!(!text.contains(r#"reason="rejected""#));
}

#[test]
fn busy_and_locked_are_recognized_by_their_primary_code() {
    // SQLITE_BUSY, SQLITE_BUSY_SNAPSHOT (517), SQLITE_LOCKED, SQLITE_LOCKED_SHAREDCACHE (262).
    for code in [5, 517, 6, 262] {
        assert!(is_busy_code(code), "{code}");
    }
    // SQLITE_ERROR, SQLITE_CONSTRAINT_UNIQUE (2067), SQLITE_FULL.
    for code in [0, 1, 2067, 13] {
        assert!(!is_busy_code(code), "{code}");
    }
}
