//! Tests of the SVG figures: files are written to a temporary directory and
//! checked for the SVG root, title, series names and axis labels.

use super::*;

/// One degenerate trajectory case: series and landmarks (metres).
type TrajectoryCase = (Vec<Series>, Vec<(f64, f64)>);
/// One named line series, as taken by `lines_svg`.
type NamedLine = (String, Vec<(f64, f64)>);

/// Reads a written figure, checking that it looks like one complete SVG file.
fn read_svg(path: &Path) -> String {
    let text = std::fs::read_to_string(path).expect("figure file exists");
    assert!(text.contains("<svg"), "no <svg> root in {text}");
    assert!(text.trim_end().ends_with("</svg>"), "unterminated SVG");
    text
}

/// A small square trajectory with the four series kinds of the benchmark.
fn sample_series() -> Vec<Series> {
    let square = vec![(0.0, 0.0), (4.0, 0.0), (4.0, 2.0), (0.0, 2.0), (0.0, 0.0)];
    let drift: Vec<(f64, f64)> = square
        .iter()
        .map(|&(x, y)| (x * 1.05, y + 0.1 * x))
        .collect();
    vec![
        Series {
            name: "truth".into(),
            points: square.clone(),
            style: SeriesStyle::Line,
        },
        Series {
            name: "odometry".into(),
            points: drift,
            style: SeriesStyle::Line,
        },
        Series {
            name: "fixes".into(),
            points: square[..4].to_vec(),
            style: SeriesStyle::Points,
        },
        Series {
            name: "EKF".into(),
            points: square,
            style: SeriesStyle::Line,
        },
    ]
}

#[test]
fn trajectory_contains_title_names_labels() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("traj.svg");
    trajectory_svg(
        &path,
        "Run A & B",
        &sample_series(),
        &[(1.0, 1.0), (3.0, 1.0)],
    )
    .unwrap();
    let text = read_svg(&path);
    for needle in [
        "Run A &amp; B",
        "truth",
        "odometry",
        "fixes",
        "EKF",
        "landmarks",
        "x (m)",
        "y (m)",
    ] {
        assert!(text.contains(needle), "missing {needle:?}");
    }
    assert!(text.contains("<polyline"), "no line series drawn");
    assert!(text.contains("<circle"), "no point markers drawn");
}

#[test]
fn trajectory_degenerate_inputs_do_not_panic() {
    let dir = tempfile::tempdir().unwrap();
    let one = |name: &str, points: Vec<(f64, f64)>, style| Series {
        name: name.into(),
        points,
        style,
    };
    let cases: Vec<TrajectoryCase> = vec![
        (vec![], vec![]),
        (vec![one("empty", vec![], SeriesStyle::Line)], vec![]),
        (
            vec![one("single", vec![(2.0, 3.0)], SeriesStyle::Line)],
            vec![],
        ),
        (
            vec![one("same", vec![(1.0, 1.0); 5], SeriesStyle::Points)],
            vec![(1.0, 1.0)],
        ),
        (
            vec![one(
                "vertical",
                vec![(0.0, 0.0), (0.0, 5.0)],
                SeriesStyle::Line,
            )],
            vec![],
        ),
        (
            vec![one(
                "nan",
                vec![(f64::NAN, 1.0), (f64::INFINITY, 0.0)],
                SeriesStyle::Line,
            )],
            vec![],
        ),
        (vec![], vec![(0.0, 0.0)]),
        (
            vec![one(
                "huge",
                vec![(-1e300, 0.0), (1e300, 1e300)],
                SeriesStyle::Line,
            )],
            vec![],
        ),
    ];
    for (i, (series, landmarks)) in cases.iter().enumerate() {
        let path = dir.path().join(format!("case{i}.svg"));
        trajectory_svg(&path, "degenerate", series, landmarks).unwrap();
        let text = read_svg(&path);
        for s in series {
            assert!(text.contains(&s.name), "case {i}: missing {}", s.name);
        }
    }
}

#[test]
fn lines_contains_title_names_labels() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("lines.svg");
    let series = vec![
        (
            "EKF".to_string(),
            vec![(2.5, 0.02), (3.0, 0.03), (4.0, 0.05)],
        ),
        (
            "fixes only".to_string(),
            vec![(2.5, 0.04), (3.0, 0.06), (4.0, 0.09)],
        ),
    ];
    lines_svg(
        &path,
        "Error vs height",
        "ceiling height (m)",
        "RMS error (m)",
        &series,
    )
    .unwrap();
    let text = read_svg(&path);
    for needle in [
        "Error vs height",
        "EKF",
        "fixes only",
        "ceiling height (m)",
        "RMS error (m)",
    ] {
        assert!(text.contains(needle), "missing {needle:?}");
    }
    assert!(text.matches("<circle").count() >= 6, "markers missing");
}

#[test]
fn lines_degenerate_inputs_do_not_panic() {
    let dir = tempfile::tempdir().unwrap();
    let cases: Vec<Vec<NamedLine>> = vec![
        vec![],
        vec![("empty".into(), vec![])],
        vec![("single".into(), vec![(3.0, 0.1)])],
        vec![("flat".into(), vec![(1.0, 0.0), (2.0, 0.0), (3.0, 0.0)])],
        vec![("nan".into(), vec![(f64::NAN, f64::NAN)])],
    ];
    for (i, series) in cases.iter().enumerate() {
        let path = dir.path().join(format!("lines{i}.svg"));
        lines_svg(&path, "t", "x", "y", series).unwrap();
        let text = read_svg(&path);
        for (name, _) in series {
            assert!(text.contains(name.as_str()), "case {i}: missing {name}");
        }
    }
}

#[test]
fn unwritable_path_error_names_file() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("no-such-dir").join("fig.svg");
    let err = lines_svg(&path, "t", "x", "y", &[]).unwrap_err();
    assert!(matches!(err, PlotError::Write { .. }));
    assert!(err.to_string().contains("fig.svg"), "{err}");
    let err = trajectory_svg(&path, "t", &[], &[]).unwrap_err();
    assert!(
        err.to_string().contains(&path.display().to_string()),
        "{err}"
    );
}

#[test]
fn auto_range_margins_and_degenerate() {
    let (lo, hi) = auto_range([0.0, 10.0].into_iter());
    assert!((lo + 0.5).abs() < 1e-12 && (hi - 10.5).abs() < 1e-12);
    assert_eq!(auto_range(std::iter::empty()), (0.0, 1.0));
    assert_eq!(auto_range([0.0, 0.0].into_iter()), (-1.0, 1.0));
    let (lo, hi) = auto_range([5.0].into_iter());
    assert!((lo - 4.5).abs() < 1e-12 && (hi - 5.5).abs() < 1e-12);
    assert_eq!(auto_range([f64::NAN].into_iter()), (0.0, 1.0));
}

#[test]
fn equal_scale_gives_same_metres_per_pixel() {
    let (x, y) = equal_scale((0.0, 10.0), (0.0, 1.0), (500, 400));
    let (sx, sy) = ((x.1 - x.0) / 500.0, (y.1 - y.0) / 400.0);
    assert!((sx - sy).abs() < 1e-12, "{sx} vs {sy}");
    assert_eq!(x, (0.0, 10.0));
    assert!((0.5 * (y.0 + y.1) - 0.5).abs() < 1e-12, "y stays centred");
}

#[test]
fn legend_avoids_crowded_corner() {
    let pts = [(9.0, 9.0), (9.5, 9.5), (0.5, 9.5), (9.0, 0.5)];
    let pos = legend_corner(&pts, (0.0, 10.0), (0.0, 10.0));
    assert!(matches!(pos, SeriesLabelPosition::LowerLeft));
    let pos = legend_corner(&[], (0.0, 1.0), (0.0, 1.0));
    assert!(matches!(pos, SeriesLabelPosition::UpperRight));
}
