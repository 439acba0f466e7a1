//! Colour calibration from a robot's own frames: rendered frames under known
//! landmarks are saved as PNG with a labels file, the palette is learned from
//! them as `calibrate-colors --labels` does, and it detects the LEDs of new
//! frames with the right colours.

mod common;

use asterism_edge::cli::calibrate::{palette_from_labels, point_config_at, write_palette};
use asterism_edge::sim::scenarios;
use common::{clear_leds, detector, scenario, shots_at};

#[test]
fn a_palette_learned_from_labelled_pngs_names_every_led_of_new_frames() {
    let s = scenario(scenarios::STATIC_LAB);
    let dir = tempfile::tempdir().unwrap();
    let mut labels = Vec::new();
    let poses = [
        s.robot.start,
        [1.2, 1.8, 0.5],
        [4.6, 2.1, -2.0],
        [2.0, 4.4, 2.8],
    ];
    let shots = poses.iter().flat_map(|p| shots_at(&s, *p, 0, 1));
    for (i, shot) in shots.enumerate() {
        let name = format!("frame-{i}.png");
        let (w, h) = (shot.frame.width, shot.frame.height);
        image::RgbImage::from_raw(w, h, shot.frame.data.clone())
            .unwrap()
            .save(dir.path().join(&name))
            .unwrap();
        let leds: Vec<_> = shot
            .truth
            .leds
            .iter()
            .filter(|l| l.lit)
            .map(|l| serde_json::json!({"x": l.pixel[0], "y": l.pixel[1], "colour": l.colour}))
            .collect();
        labels.push(serde_json::json!({"image": name, "leds": leds}));
    }
    let labels_path = dir.path().join("labels.json");
    std::fs::write(&labels_path, serde_json::to_string(&labels).unwrap()).unwrap();
    let palette = palette_from_labels(&labels_path).expect("palette");
    let mut names: Vec<_> = palette.classes.iter().map(|c| c.name.clone()).collect();
    names.sort();
    let mut expected: Vec<_> = s.map_document.palette.clone();
    expected.sort();
    assert_eq!(names, expected);

    // Saved, the configuration points at it and loads it.
    let config = dir.path().join("edge.toml");
    std::fs::write(
        &config,
        "[server]\nurl = \"http://127.0.0.1:1\"\nrobot_id = \"r\"\n",
    )
    .unwrap();
    let out = dir.path().join("palette.json");
    write_palette(&palette, &out).unwrap();
    point_config_at(&config, &out).unwrap();
    let text = std::fs::read_to_string(&config).unwrap();
    assert!(text.contains("palette = \"palette.json\""), "{text}");

    // New frames from elsewhere: every lit LED away from the border gets its colour.
    let mut det = detector(&s, &palette);
    let mut blobs = Vec::new();
    for shot in shots_at(&s, [2.2, 3.4, 1.0], 0, 2) {
        det.detect(&shot.frame.data, &mut blobs).unwrap();
        for led in clear_leds(&s, &shot.truth) {
            let [x, y] = led.pixel;
            let near = blobs
                .iter()
                .find(|b| (b.centroid_px.x - x).hypot(b.centroid_px.y - y) < 1.0);
            let name = near.and_then(|b| b.colour).map(|c| {
                det.params().palette.as_ref().unwrap().classes[usize::from(c)]
                    .name
                    .clone()
            });
            assert_eq!(
                name.as_deref(),
                Some(led.colour.as_str()),
                "LED at {x:.1},{y:.1}"
            );
        }
    }
}
