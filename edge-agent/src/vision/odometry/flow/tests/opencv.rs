//! The OpenCV fixtures: the pyramid bit for bit, the tracks of `calcOpticalFlowPyrLK` on
//! rubberwhale and basketball, and graf1 → graf3 against its known homography.

use serde_json::Value;

use super::{dist, median, pyramid};
use crate::vision::odometry::flow::*;
use crate::vision::test_support::shared_data_dir;

/// FNV-1a 64 checksum (the generator computes the same).
fn fnv1a64(bytes: impl IntoIterator<Item = u8>) -> String {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in bytes {
        h = (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3);
    }
    format!("{h:016x}")
}

/// Grey image as `cv2.cvtColor(cv2.imread(p, IMREAD_COLOR), COLOR_BGR2GRAY)` computes it.
fn load_grey(rel: &str) -> (Vec<u8>, usize, usize) {
    let path = shared_data_dir().join(rel);
    let img = image::open(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let rgb = img.to_rgb8();
    let grey = rgb
        .pixels()
        .map(|p| {
            let [r, g, b] = p.0.map(u32::from);
            ((r * 4899 + g * 9617 + b * 1868 + 8192) >> 14) as u8
        })
        .collect();
    (grey, rgb.width() as usize, rgb.height() as usize)
}

fn fixture(name: &str) -> Value {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/src/vision/odometry/testdata/opencv/"
    );
    let text = std::fs::read_to_string(format!("{path}lk_{name}.json")).expect("fixture");
    serde_json::from_str(&text).expect("fixture JSON")
}

fn points(v: &Value) -> Vec<[f32; 2]> {
    let xy = |p: &Value| [p[0].as_f64().unwrap() as f32, p[1].as_f64().unwrap() as f32];
    v.as_array().expect("point list").iter().map(xy).collect()
}

#[test]
fn pyramid_matches_opencv_bit_for_bit() {
    let fx = fixture("rubberwhale");
    let (grey, w, h) = load_grey(fx["prev"].as_str().unwrap());
    let p = pyramid(&grey, w, h);
    let levels = fx["prev_pyramid"].as_array().unwrap();
    assert_eq!(levels.len(), p.levels().len());
    for (i, (want, got)) in levels.iter().zip(p.levels()).enumerate() {
        assert_eq!(
            want["width"].as_u64().unwrap() as usize,
            got.width(),
            "level {i}"
        );
        assert_eq!(
            want["height"].as_u64().unwrap() as usize,
            got.height(),
            "level {i}"
        );
        let le = |v: &[i16]| v.iter().flat_map(|d| d.to_le_bytes()).collect::<Vec<u8>>();
        assert_eq!(
            want["image_fnv1a64"],
            fnv1a64(got.image().iter().copied()),
            "level {i} image"
        );
        assert_eq!(want["dx_fnv1a64"], fnv1a64(le(got.dx())), "level {i} dx");
        assert_eq!(want["dy_fnv1a64"], fnv1a64(le(got.dy())), "level {i} dy");
    }
}

/// Loads a fixture's images (asserting the grey checksums) and tracks its points.
fn track_fixture(fx: &Value) -> (Vec<[f32; 2]>, Vec<Track>) {
    let (a, w, h) = load_grey(fx["prev"].as_str().unwrap());
    let (b, _, _) = load_grey(fx["next"].as_str().unwrap());
    assert_eq!(
        fx["prev_grey_fnv1a64"],
        fnv1a64(a.iter().copied()),
        "grey conversion"
    );
    assert_eq!(
        fx["next_grey_fnv1a64"],
        fnv1a64(b.iter().copied()),
        "grey conversion"
    );
    let (pa, pb) = (pyramid(&a, w, h), pyramid(&b, w, h));
    let pts = points(&fx["points"]);
    let mut tracker = LkTracker::new(LkParams::default()).unwrap();
    let mut out = Vec::new();
    tracker.track(&pa, &pb, &pts, None, &mut out).unwrap();
    (pts, out)
}

fn check_against_opencv(name: &str) {
    let fx = fixture(name);
    let (_, out) = track_fixture(&fx);
    let cv_pts = points(&fx["next_points"]);
    let cv_status: Vec<bool> = fx["status"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| s == 1)
        .collect();
    let cv_err: Vec<f64> = fx["err"]
        .as_array()
        .unwrap()
        .iter()
        .map(|e| e.as_f64().unwrap())
        .collect();
    let n = out.len();
    let same_status = out
        .iter()
        .zip(&cv_status)
        .filter(|(t, s)| (t.status == TrackStatus::Tracked) == **s)
        .count();
    let (mut both, mut close, mut err_close, mut diffs) = (0, 0, 0, Vec::new());
    for (k, t) in out.iter().enumerate() {
        if t.status == TrackStatus::Tracked && cv_status[k] {
            both += 1;
            let d = dist(t.point, cv_pts[k]);
            close += usize::from(d < 0.05);
            err_close += usize::from((f64::from(t.error) - cv_err[k]).abs() < 0.1);
            diffs.push(d);
        }
    }
    println!(
        "{name}: status agrees {same_status}/{n}; of {both} tracked by both, {close} within 0.05 px \
         (median {:.4} px), error within 0.1 DN for {err_close}",
        median(diffs.clone())
    );
    assert!(
        same_status as f64 >= 0.95 * n as f64,
        "status agreement {same_status}/{n}"
    );
    assert!(
        close as f64 >= 0.95 * both as f64,
        "position agreement {close}/{both}"
    );
    assert!(
        err_close as f64 >= 0.95 * both as f64,
        "error agreement {err_close}/{both}"
    );
}

#[test]
fn rubberwhale_matches_opencv() {
    check_against_opencv("rubberwhale");
}

#[test]
fn basketball_matches_opencv() {
    check_against_opencv("basketball");
}

/// Parses the 3×3 matrix of an OpenCV FileStorage XML file (`<data>` holds 9 numbers).
fn parse_opencv_xml_matrix(text: &str) -> [[f64; 3]; 3] {
    let start = text.find("<data>").expect("<data>") + "<data>".len();
    let end = text.find("</data>").expect("</data>");
    let v: Vec<f64> = text[start..end]
        .split_whitespace()
        .map(|s| s.parse().expect("number"))
        .collect();
    assert_eq!(v.len(), 9, "3×3 matrix");
    [[v[0], v[1], v[2]], [v[3], v[4], v[5]], [v[6], v[7], v[8]]]
}

#[test]
fn graf_homography_fraction_matches_opencv() {
    let fx = fixture("graf");
    let xml = std::fs::read_to_string(shared_data_dir().join("opencv-samples/H1to3p.xml")).unwrap();
    let hm = parse_opencv_xml_matrix(&xml);
    let (pts, out) = track_fixture(&fx);
    let tol = fx["homography_tol_px"].as_f64().unwrap();
    let good = pts
        .iter()
        .zip(&out)
        .filter(|(p, t)| {
            let (x, y) = (f64::from(p[0]), f64::from(p[1]));
            let r = |i: usize| hm[i][0] * x + hm[i][1] * y + hm[i][2];
            let hp = [(r(0) / r(2)) as f32, (r(1) / r(2)) as f32];
            t.status == TrackStatus::Tracked && f64::from(dist(t.point, hp)) < tol
        })
        .count();
    let ours = good as f64 / pts.len() as f64;
    let theirs = fx["opencv_fraction_within_tol"].as_f64().unwrap();
    println!("graf1→graf3: {ours:.4} of points within {tol} px of H·p (OpenCV {theirs:.4})");
    assert!(
        ours + 1.0 / pts.len() as f64 >= theirs,
        "ours {ours}, OpenCV {theirs}"
    );
}
