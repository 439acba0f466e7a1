//! Strategies of the fuzz properties: doubles that break rules, and structured observations,
//! hellos and edge messages built from them.

use super::*;
// ---- Strategies.

/// Doubles that break rules: NaN, infinities, signed zeros, subnormals, huge values.
pub(super) fn nasty_f64() -> impl Strategy<Value = f64> {
    select(vec![
        f64::NAN,
        -f64::NAN,
        f64::INFINITY,
        f64::NEG_INFINITY,
        0.0,
        -0.0,
        5e-324,
        f64::MIN_POSITIVE,
        f64::MAX,
        f64::MIN,
        1e300,
        -1e300,
        1e6,
        1.0e6 + 1e-9,
        4.0,
        -4.0000001,
        0.5,
        1e-6,
        0.2,
        60.0,
    ])
}

pub(super) fn any_f64(typical: std::ops::Range<f64>) -> impl Strategy<Value = f64> {
    prop_oneof![20 => typical, 1 => nasty_f64(), 1 => any::<f64>()]
}

pub(super) fn covariance() -> impl Strategy<Value = Vec<f64>> {
    prop_oneof![
        // Valid-looking: a diagonal with small symmetric terms.
        20 => (vec(0.0f64..1.0, 3), vec(-0.01f64..0.01, 3)).prop_map(|(d, o)| vec![
            d[0], o[0], o[1], o[0], d[1], o[2], o[1], o[2], d[2],
        ]),
        // Huge off-diagonal terms with small variances: indefinite.
        1 => (select(vec![1e300, f64::MAX, 1e155, 1e10]), 0.0f64..1.0).prop_map(|(c, d)| vec![
            d, c, 0.0, c, d, 0.0, 0.0, 0.0, d,
        ]),
        2 => vec(any_f64(-2.0..2.0), 9),
        1 => vec(any_f64(-2.0..2.0), 0..13),
    ]
}

pub(super) fn odometry_strategy() -> impl Strategy<Value = pb::Odometry> {
    (
        any_f64(-100.0..100.0),
        any_f64(-100.0..100.0),
        any_f64(-4.0..4.0),
        covariance(),
    )
        .prop_map(|(x, y, theta, covariance)| pb::Odometry {
            x,
            y,
            theta,
            covariance,
        })
}

pub(super) fn colour() -> impl Strategy<Value = String> {
    prop_oneof![
        40 => select(vec!["red", "green", "blue"]).prop_map(str::to_owned),
        1 => Just(String::new()),
        1 => any::<String>(),
        1 => select(vec![64usize, 65, 1000]).prop_map(|n| "c".repeat(n)),
    ]
}

pub(super) fn led_strategy() -> impl Strategy<Value = pb::LedDetection> {
    // Mostly a unit vector above the horizon (the kind the edge sends), sometimes garbage.
    let bearing = prop_oneof![
        12 => (-1.0f64..1.0, -1.0f64..1.0, 0.05f64..1.0, 0.999f64..1.001).prop_map(
            |(x, y, z, scale)| {
                let n = (x * x + y * y + z * z).sqrt();
                (x / n * scale, y / n * scale, z / n * scale)
            }
        ),
        1 => (any_f64(-1.0..1.0), any_f64(-1.0..1.0), any_f64(-1.0..1.0)),
    ];
    let area = prop_oneof![
        12 => 0.0f32..500.0,
        1 => select(vec![f32::NAN, f32::INFINITY, f32::NEG_INFINITY, -1.0, -0.0, f32::MAX]),
        1 => any::<f32>(),
    ];
    (bearing, colour(), area, any_f64(1e-6..0.5)).prop_map(
        |((bearing_x, bearing_y, bearing_z), colour, area_px, sigma)| pb::LedDetection {
            bearing_x,
            bearing_y,
            bearing_z,
            colour,
            area_px,
            sigma,
        },
    )
}

pub(super) fn timestamp_strategy() -> impl Strategy<Value = prost_types::Timestamp> {
    let seconds = prop_oneof![
        20 => 1_700_000_000i64..1_900_000_000,
        1 => select(vec![
            -1i64, 0, 1, i64::MAX, i64::MIN, 9_223_372_036, 9_223_372_037,
        ]),
        1 => any::<i64>(),
    ];
    let nanos = prop_oneof![
        20 => 0i32..1_000_000_000,
        1 => select(vec![-1i32, 0, 999_999_999, 1_000_000_000, i32::MAX, i32::MIN]),
        1 => any::<i32>(),
    ];
    (seconds, nanos).prop_map(|(seconds, nanos)| prost_types::Timestamp { seconds, nanos })
}

pub(super) fn words_strategy() -> impl Strategy<Value = pb::VisualWords> {
    let id = prop_oneof![
        12 => "[a-z0-9-]{1,16}",
        1 => Just(String::new()),
        1 => select(vec![64usize, 65]).prop_map(|n| "v".repeat(n)),
    ];
    let count =
        prop_oneof![20 => 1u32..1000, 1 => select(vec![0u32, 1_000_000, 1_000_001, u32::MAX])];
    let entries = prop_oneof![
        // Distinct words (sorted and deduplicated), or repeats.
        8 => vec((0u32..100_000, count.clone()), 0..40),
        1 => vec((0u32..5, count.clone()), 0..10),
        1 => vec((any::<u32>(), Just(1u32)), 4090..4100),
    ];
    (
        id,
        entries,
        prop::option::weighted(0.05, vec(any::<u32>(), 0..5)),
    )
        .prop_map(|(vocabulary_id, entries, extra_counts)| {
            let (word, mut count): (Vec<u32>, Vec<u32>) = entries.into_iter().unzip();
            if let Some(extra) = extra_counts {
                count.extend(extra);
            }
            pb::VisualWords {
                vocabulary_id,
                word,
                count,
            }
        })
}

pub(super) fn observation_strategy() -> impl Strategy<Value = pb::Observation> {
    let seq = prop_oneof![
        20 => 1u64..1_000_000,
        1 => select(vec![0u64, 1, MAX_SEQ - 1, MAX_SEQ, MAX_SEQ + 1, u64::MAX]),
        1 => any::<u64>(),
    ];
    let stats = (
        any::<u32>(),
        any::<u32>(),
        any_f64(0.0..0.1),
        any_f64(0.0..5.0),
        any::<bool>(),
    )
        .prop_map(
            |(tracked, inliers, rms_residual_m, ceiling_height_m, degraded)| {
                pb::VisualOdometryStats {
                    tracked,
                    inliers,
                    rms_residual_m,
                    ceiling_height_m,
                    degraded,
                }
            },
        );
    let leds = prop_oneof![19 => vec(led_strategy(), 0..8), 1 => vec(led_strategy(), 60..70)];
    (
        seq,
        prop::option::weighted(0.95, timestamp_strategy()),
        prop::option::weighted(0.85, odometry_strategy()),
        prop::option::weighted(0.3, odometry_strategy()),
        leds,
        prop::option::weighted(0.2, stats),
        prop::option::weighted(0.25, words_strategy()),
    )
        .prop_map(
            |(
                seq,
                capture_time,
                wheel_odometry,
                visual_odometry,
                leds,
                visual_odometry_stats,
                words,
            )| {
                pb::Observation {
                    seq,
                    capture_time,
                    wheel_odometry,
                    leds,
                    visual_odometry,
                    visual_odometry_stats,
                    words,
                }
            },
        )
}

pub(super) fn hello_strategy() -> impl Strategy<Value = pb::Hello> {
    let camera = (
        any::<u32>(),
        any::<u32>(),
        colour(),
        any_f64(100.0..1000.0),
        any_f64(0.0..200.0),
    )
        .prop_map(
            |(width_px, height_px, distortion_model, fx_px, frame_rate_hz)| pb::CameraSummary {
                width_px,
                height_px,
                distortion_model,
                fx_px,
                fy_px: fx_px,
                frame_rate_hz,
            },
        );
    let mounting = vec(any_f64(-1.0..6.0), 5).prop_map(|v| pb::Mounting {
        camera_x: v[0],
        camera_y: v[1],
        camera_z: v[2],
        roll: v[3],
        pitch: v[4],
    });
    let errors = vec(any_f64(0.0..0.3), 3).prop_map(|v| pb::BearingErrors {
        calibration_sigma_rad: v[0],
        rocking_sigma_rad: v[1],
        rocking_time_constant_s: v[2] * 300.0,
    });
    (
        (colour(), colour()),
        prop::option::of(camera),
        prop::option::of(mounting),
        any::<u64>(),
        prop::option::of(errors),
        prop::option::of(timestamp_strategy()),
    )
        .prop_map(
            |(
                (robot_id, software_version),
                camera,
                mounting,
                session,
                bearing_errors,
                sent_time,
            )| {
                pb::Hello {
                    robot_id,
                    software_version,
                    camera,
                    mounting,
                    session,
                    bearing_errors,
                    sent_time,
                    motion_limits: None,
                    ir_reach: None,
                }
            },
        )
}

pub(super) fn edge_message_strategy() -> impl Strategy<Value = pb::EdgeMessage> {
    prop_oneof![
        1 => hello_strategy().prop_map(|h| Some(pb::edge_message::Body::Hello(h))),
        4 => observation_strategy().prop_map(|o| Some(pb::edge_message::Body::Observation(o))),
        1 => Just(None),
    ]
    .prop_map(|body| pb::EdgeMessage { body })
}

pub(super) fn limits_strategy() -> impl Strategy<Value = ObservationLimits> {
    let latest = prop_oneof![
        12 => Just(i64::MAX),
        2 => 1_700_000_000_000_000_000i64..1_900_000_000_000_000_000,
        1 => any::<i64>(),
    ];
    let max_leds = prop_oneof![4 => Just(64usize), 1 => 0usize..70];
    (max_leds, latest, any::<bool>()).prop_map(|(max_leds, latest_capture_ns, edge)| {
        ObservationLimits {
            max_leds,
            latest_capture_ns,
            ahead_rule: if edge {
                super::super::AHEAD_OF_EDGE
            } else {
                super::super::AHEAD_OF_SERVER
            },
        }
    })
}
