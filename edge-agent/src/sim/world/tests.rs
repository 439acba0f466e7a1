//! The per-frame loop: the examples' frames show lit LEDs with their truth, and free-running
//! flashes partly miss the exposure. The frame's exposure comes from the IR handshake: robots
//! sharing a world queue first-in first-out at a landmark, an unanswered trigger exposes unlit,
//! and the difference image's dark frame carries no LED light.

use super::{SharedIr, SimOptions, Simulation, ir_world};
use crate::sim::scenarios;
use crate::sim::test_support::{dark_scenario, example};

#[test]
fn simulation_of_the_examples_yields_lit_leds_with_truth() {
    for text in [scenarios::STATIC_LAB, scenarios::SIMILAR_LAMP] {
        let s = example(text);
        let mut sim = Simulation::from_scenario(&s, SimOptions::default()).expect("valid camera");
        let f = sim.step().unwrap().expect("first frame");
        let truth = f.render.expect("rendered");
        assert!(
            truth.leds.iter().filter(|l| l.lit).count() >= 2,
            "{}: {:?}",
            s.name,
            truth.leds
        );
        let img = sim.frame();
        let lit = truth.leds.iter().find(|l| l.lit).unwrap();
        let p = img.pixel(lit.pixel[0].round() as u32, lit.pixel[1].round() as u32);
        assert!(p.iter().any(|&v| v > 100), "{}: LED pixel {p:?}", s.name);
    }
    let mut s = example(scenarios::STATIC_LAB);
    s.leds.flash.synchronized = false;
    let mut sim = Simulation::from_scenario(&s, SimOptions::default()).expect("valid camera");
    let mut fractions = Vec::new();
    while let Some(f) = sim.step().unwrap() {
        fractions.extend(f.render.unwrap().leds.iter().map(|l| l.lit_fraction));
    }
    assert!(
        fractions.iter().any(|&x| x > 0.0 && x < 1.0),
        "free-running flashes partly miss the exposure"
    );
    assert!(fractions.contains(&0.0));
}

/// A still robot under the test landmark at (0, 0, 2.5), without timing jitter.
fn still_scenario() -> crate::sim::scenario::Scenario {
    let mut s = dark_scenario(&[[-0.1, 0.0, 2.5], [0.1, 0.0, 2.5]]);
    s.leds.flash.jitter_sigma_s = 0.0;
    s.duration_s = 0.2;
    s
}

fn sim_in(
    s: &crate::sim::scenario::Scenario,
    world: &crate::trigger::IrWorld,
    code: u16,
) -> Simulation {
    let options = SimOptions {
        render: true,
        shared_ir: Some(SharedIr {
            world: world.clone(),
            robot_code: code,
            clock_offset_s: 0.0,
        }),
    };
    Simulation::from_scenario(s, options).expect("simulation")
}

#[test]
fn a_lone_robot_exposes_inside_the_flash_after_the_shutter_delay() {
    let s = still_scenario();
    let f = &s.leds.flash;
    let mut sim = Simulation::from_scenario(&s, SimOptions::default()).expect("simulation");
    let step = sim.step().unwrap().expect("frame");
    let flash = step.flashes[0].expect("landmark answered");
    // Trigger at 0: decoded after the IR latency, the flash starts, the shutter follows.
    assert!((flash.start - f.ir_latency_s).abs() < 1e-12, "{flash:?}");
    assert!((flash.end - flash.start - f.length_s).abs() < 1e-12);
    let expected_start = f.ir_latency_s + f.shutter_delay_s;
    assert!(
        (step.exposure.start - expected_start).abs() < 1e-12,
        "{:?}",
        step.exposure
    );
    assert!(step.exposure.end <= flash.end, "exposure inside the flash");
    assert!(step.render.unwrap().leds.iter().all(|l| l.lit));
}

#[test]
fn two_robots_under_one_landmark_are_served_first_in_first_out() {
    let s = still_scenario();
    let f = s.leds.flash.clone();
    let world = ir_world(&s, 7).expect("world");
    let mut first = sim_in(&s, &world, 1);
    let mut second = sim_in(&s, &world, 2);
    let a = first.step().unwrap().expect("frame");
    let b = second.step().unwrap().expect("frame");
    let (fa, fb) = (a.flashes[0].unwrap(), b.flashes[0].unwrap());
    // The second robot's flash waits for the first window and the turnaround.
    assert!(
        (fb.start - (fa.end + f.turnaround_s)).abs() < 1e-12,
        "{fa:?} {fb:?}"
    );
    assert!(b.exposure.start > a.exposure.end, "its shutter opens later");
    assert!(
        b.render.unwrap().leds.iter().all(|l| l.lit),
        "and it is still lit"
    );
    assert_eq!(world.stats().requests, 2);
}

#[test]
fn a_robot_out_of_the_cone_exposes_unlit_after_the_timeout() {
    let mut s = still_scenario();
    s.leds.flash.ir_cone_half_angle_deg = 5.0;
    s.robot.start = [1.0, 0.0, 0.0];
    let mut sim = Simulation::from_scenario(&s, SimOptions::default()).expect("simulation");
    let step = sim.step().unwrap().expect("frame");
    assert_eq!(step.flashes, vec![None]);
    assert!((step.exposure.start - s.leds.flash.answer_timeout_s).abs() < 1e-12);
    assert!(step.render.unwrap().leds.iter().all(|l| !l.lit));
}

#[test]
fn the_dark_frame_shows_the_ceiling_without_the_leds() {
    let mut s = example(scenarios::STATIC_LAB);
    s.leds.flash.difference_image = true;
    s.camera.noise = false;
    let mut sim = Simulation::from_scenario(&s, SimOptions::default()).expect("simulation");
    let step = sim.step().unwrap().expect("frame");
    assert!(step.has_dark_frame);
    let truth = step.render.unwrap();
    let led = truth.leds.iter().find(|l| l.lit).expect("a lit LED");
    let (x, y) = (led.pixel[0].round() as u32, led.pixel[1].round() as u32);
    let lit: u32 = sim.frame().pixel(x, y).iter().map(|&v| u32::from(v)).sum();
    let dark: u32 = sim
        .dark_frame()
        .pixel(x, y)
        .iter()
        .map(|&v| u32::from(v))
        .sum();
    assert!(lit > dark + 150, "lit {lit} vs dark {dark} at the LED");
    // Away from LEDs the two exposures agree up to lamp flicker between them.
    let (a, b) = (sim.frame().pixel(5, 5), sim.dark_frame().pixel(5, 5));
    for c in 0..3 {
        assert!(a[c].abs_diff(b[c]) <= 12, "ambient {a:?} vs {b:?}");
    }
}
