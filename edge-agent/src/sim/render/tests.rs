//! Rendering: LED placement, centroids, flash overlap, lamp flicker, sensor noise.

use crate::sim::pose::Twist;
use crate::sim::render::{Frame, Interval, RenderTruth, Renderer};
use crate::sim::scenario::{Lamp, Scenario};
use crate::sim::test_support::{Pinhole, dark_scenario};
use asterism_model::Pose2;

const EXPOSURE: Interval = Interval {
    start: 0.0,
    end: 0.005,
};
const FLASH: Option<Interval> = Some(Interval {
    start: -0.001,
    end: 0.006,
});

fn render(
    s: &Scenario,
    pose: Pose2,
    exposure: Interval,
    flash: Option<Interval>,
) -> (Frame, RenderTruth) {
    let mut r = Renderer::new(s, Box::new(Pinhole::vga()));
    let mut f = Frame::new(640, 480);
    let t = r
        .render(
            &pose,
            &Twist::default(),
            (0.0, 0.0),
            exposure,
            &[flash],
            &mut f,
        )
        .expect("render");
    (f, t)
}

/// Intensity-weighted centroid of channel `c` over the whole frame, and the channel's sum.
fn centroid(f: &Frame, c: usize) -> (f64, f64, f64) {
    let (mut sx, mut sy, mut sw) = (0.0, 0.0, 0.0);
    for y in 0..f.height {
        for x in 0..f.width {
            let v = f.pixel(x, y)[c] as f64;
            sx += v * x as f64;
            sy += v * y as f64;
            sw += v;
        }
    }
    (sx / sw, sy / sw, sw)
}

#[test]
fn led_straight_above_an_untilted_camera_lands_on_the_principal_point() {
    let s = dark_scenario(&[[2.0, 3.0, 2.8], [2.3, 3.0, 2.8]]);
    let (_, t) = render(&s, Pose2::new(2.0, 3.0, 0.7), EXPOSURE, FLASH);
    let led = t.leds.iter().find(|l| l.led_index == 0).expect("in view");
    assert!(
        (led.pixel[0] - 319.5).abs() < 1e-9 && (led.pixel[1] - 239.5).abs() < 1e-9,
        "{:?}",
        led.pixel
    );
    // and the convention: an LED ahead of the robot appears towards the image top, one to its left
    // towards the image right (camera x = base +y, camera y = base −x)
    let s = dark_scenario(&[[2.5, 3.0, 2.8], [2.0, 3.5, 2.8]]);
    let (_, t) = render(&s, Pose2::new(2.0, 3.0, 0.0), EXPOSURE, FLASH);
    let (ahead, left) = (t.leds[0].pixel, t.leds[1].pixel);
    assert!(
        ahead[1] < 239.5 - 50.0 && (ahead[0] - 319.5).abs() < 1e-9,
        "{ahead:?}"
    );
    assert!(
        left[0] > 319.5 + 50.0 && (left[1] - 239.5).abs() < 1e-9,
        "{left:?}"
    );
}

#[test]
fn recorded_centre_is_the_centroid_of_the_noiseless_spot() {
    for (x, y) in [(2.23, 3.11), (1.37, 2.46), (2.9, 3.6)] {
        let s = dark_scenario(&[[x, y, 2.8], [x + 5.0, y, 2.8]]);
        let (f, t) = render(&s, Pose2::new(2.0, 3.0, 0.4), EXPOSURE, FLASH);
        let led = &t.leds[0];
        assert!(led.lit && t.leds.len() == 1);
        let (cx, cy, _) = centroid(&f, 0);
        let err = (cx - led.pixel[0]).hypot(cy - led.pixel[1]);
        assert!(
            err < 0.05,
            "centroid ({cx}, {cy}) vs truth {:?}: {err} px",
            led.pixel
        );
    }
}

#[test]
fn led_outside_its_flash_is_not_drawn_and_partial_flashes_dim_it() {
    let s = dark_scenario(&[[2.1, 3.0, 2.8], [2.4, 3.0, 2.8]]);
    let pose = Pose2::new(2.0, 3.0, 0.0);
    let late = Some(Interval {
        start: 0.0051,
        end: 0.01,
    });
    let (f, t) = render(&s, pose, EXPOSURE, late);
    assert!(f.data.iter().all(|&v| v == 0), "nothing drawn");
    assert!(t.leds.len() == 2 && t.leds.iter().all(|l| !l.lit && l.lit_fraction == 0.0));
    let (_, _, full) = centroid(&render(&s, pose, EXPOSURE, FLASH).0, 0);
    let half = Some(Interval {
        start: 0.0025,
        end: 0.01,
    });
    let (f, t) = render(&s, pose, EXPOSURE, half);
    let (_, _, part) = centroid(&f, 0);
    assert!((t.leds[0].lit_fraction - 0.5).abs() < 1e-12);
    assert!(
        (part / full - 0.5).abs() < 0.02,
        "half the flash gives half the light: {}",
        part / full
    );
}

#[test]
fn lamps_flicker_at_100_hz() {
    // 2 ms exposures 5 ms apart (half a 100 Hz period): a lamp of depth m at phase 0 integrates
    // ∫(1 + m cos ωt) dt, so the two exposures differ by the analytic ratio.
    let mut s = dark_scenario(&[[9.0, 9.0, 2.8], [9.2, 9.0, 2.8]]);
    s.lamps = vec![Lamp {
        centre_m: [2.0, 3.0],
        brightness_dn_per_s: 50000.0,
        flicker_depth: 0.4,
        ..Lamp::default()
    }];
    let pose = Pose2::new(2.0, 3.0, 0.0);
    let e1 = Interval {
        start: 0.0,
        end: 0.002,
    };
    let e2 = Interval {
        start: 0.005,
        end: 0.007,
    };
    let lamp_level = |f: &Frame| f.pixel(320, 240)[0] as f64;
    let (a, b) = (
        lamp_level(&render(&s, pose, e1, None).0),
        lamp_level(&render(&s, pose, e2, None).0),
    );
    let w = std::f64::consts::TAU * 100.0;
    let integral = |t0: f64, t1: f64| (t1 - t0) + 0.4 / w * ((w * t1).sin() - (w * t0).sin());
    let (pa, pb) = (
        50000.0 * integral(0.0, 0.002),
        50000.0 * integral(0.005, 0.007),
    );
    assert!(
        (a - pa.round()).abs() <= 1.0 && (b - pb.round()).abs() <= 1.0,
        "{a} vs {pa}, {b} vs {pb}"
    );
    assert!(a / b > 1.5, "flicker visible: {a} vs {b}");
}

#[test]
fn flat_patch_noise_matches_read_and_shot_noise() {
    let mut s = dark_scenario(&[[9.0, 9.0, 2.8], [9.2, 9.0, 2.8]]);
    let t = &mut s.ceiling.texture;
    (t.line_width_m, t.tile_variation, t.tile_reflectance) = (0.0, 0.0, 1.0);
    s.lighting.ambient_on_dn_per_s = 10000.0;
    s.lighting.ambient_flicker_depth = 0.0;
    (
        s.camera.noise,
        s.camera.gain,
        s.camera.read_noise_dn,
        s.camera.electrons_per_dn,
    ) = (true, 2.0, 3.0, 10.0);
    let (f, _) = render(&s, Pose2::new(2.0, 3.0, 0.0), EXPOSURE, None);
    let signal = 10000.0 * 0.005; // 50 DN at gain 1
    let mean_expect = 2.0 * signal;
    let sd_expect = (4.0 * signal / 10.0 + 9.0 + 1.0 / 12.0_f64).sqrt(); // + rounding
    let vals: Vec<f64> = f.data.iter().map(|&v| v as f64).collect();
    let n = vals.len() as f64;
    let mean = vals.iter().sum::<f64>() / n;
    let sd = (vals.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt();
    assert!(
        (mean / mean_expect - 1.0).abs() < 0.01,
        "mean {mean} vs {mean_expect}"
    );
    assert!((sd / sd_expect - 1.0).abs() < 0.03, "σ {sd} vs {sd_expect}");
}

#[test]
fn motion_blur_smears_the_spot_along_the_motion_and_keeps_its_centre() {
    let mut s = dark_scenario(&[[2.0, 3.0, 2.8], [9.0, 9.0, 2.8]]);
    s.camera.exposure_s = 0.02;
    s.leds.radiance_dn_per_s = 5000.0; // unsaturated, so second moments add
    let exposure = Interval {
        start: 0.0,
        end: 0.02,
    };
    let flash = [Some(Interval {
        start: -0.01,
        end: 0.03,
    })];
    let spread = |twist: Twist| {
        let mut r = Renderer::new(&s, Box::new(Pinhole::vga()));
        let mut f = Frame::new(640, 480);
        let t = r
            .render(
                &Pose2::new(2.0, 3.0, 0.0),
                &twist,
                (0.0, 0.0),
                exposure,
                &flash,
                &mut f,
            )
            .unwrap();
        let led = &t.leds[0];
        let (mut sy, mut syy, mut sw) = (0.0, 0.0, 0.0);
        for y in 200..280 {
            for x in 300..340 {
                let v = f.pixel(x, y)[0] as f64;
                (sy, syy, sw) = (sy + v * y as f64, syy + v * (y as f64).powi(2), sw + v);
            }
        }
        let my = sy / sw;
        ((syy / sw - my * my).sqrt(), my - led.pixel[1])
    };
    let (still, _) = spread(Twist::default());
    // 2 cm in 20 ms at 2.8 m with f = 400 px: L = 2.857 px along image y, drawn as 4 sub-poses at
    // ±L/8 and ±3L/8, which add a variance of L²·5/64
    let (moving, offset) = spread(Twist { v: 1.0, omega: 0.0 });
    let added = moving * moving - still * still;
    let expect = (0.02 * 400.0 / 2.8_f64).powi(2) * 5.0 / 64.0;
    assert!(
        (added - expect).abs() < 0.1,
        "σ still {still}, moving {moving}: added {added} vs {expect}"
    );
    assert!(
        offset.abs() < 0.1,
        "blurred centroid {offset} px from the recorded centre"
    );
}
