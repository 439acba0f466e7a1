//! The serial trigger end to end against the emulated controller: on in-memory pipes with
//! tokio's paused clock (timing faults), and on real pseudo-terminals (the byte path of a USB
//! serial adapter: faults of the line and the device disappearing).

use std::io;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use tokio_serial::{SerialPort, SerialStream};

use crate::trigger::emulator::{EmulatedAnswer, EmulatorConfig, EmulatorHandle, spawn_emulator};
use crate::trigger::ir_world::{IrLandmark, IrWorld, IrWorldConfig};
use crate::trigger::serial::{BoxedPort, Opener, SerialConfig, SerialTrigger};
use crate::trigger::{AnyTrigger, Trigger, TriggerError, TriggerOutcome, TriggerRequest};

const AT: f64 = 100.0;

fn request() -> TriggerRequest {
    TriggerRequest {
        robot_code: 0x0B0B,
        exposure_s: 1e-3,
        at: AT,
    }
}

fn two_answers() -> EmulatorConfig {
    let answer = |landmark_code, start| EmulatedAnswer {
        landmark_code,
        flash_start_us: start,
        flash_end_us: start + 2000,
    };
    EmulatorConfig::answering(vec![answer(0x11, 100), answer(0x22, 150)], 350)
}

fn config(timeout_ms: u64) -> SerialConfig {
    SerialConfig {
        exchange_timeout: Duration::from_millis(timeout_ms),
    }
}

fn assert_two_answers(outcome: &TriggerOutcome) {
    assert!(outcome.lit);
    let codes: Vec<u16> = outcome.answers.iter().map(|a| a.landmark_code).collect();
    assert_eq!(codes, [0x11, 0x22]);
    assert!((outcome.answers[0].flash_start_s - (AT + 100e-6)).abs() < 1e-9);
    assert!((outcome.answers[1].flash_end_s - (AT + 2150e-6)).abs() < 1e-9);
    assert!((outcome.shutter_time_s - (AT + 350e-6)).abs() < 1e-9);
}

fn duplex(
    emulator: EmulatorConfig,
    timeout_ms: u64,
) -> (SerialTrigger<tokio::io::DuplexStream>, EmulatorHandle) {
    let (host, controller) = tokio::io::duplex(1024);
    (
        SerialTrigger::new("duplex", host, config(timeout_ms)),
        spawn_emulator(controller, emulator),
    )
}

/// A pseudo-terminal: the host end is the slave (what a USB adapter's /dev node is), the
/// emulator gets the master.
fn pty(
    emulator: EmulatorConfig,
    timeout_ms: u64,
) -> (SerialTrigger<SerialStream>, EmulatorHandle, String) {
    let (master, slave) = SerialStream::pair().expect("open a pseudo-terminal pair");
    let name = slave.name().expect("a pty slave has a path");
    (
        SerialTrigger::new(name.clone(), slave, config(timeout_ms)),
        spawn_emulator(master, emulator),
        name,
    )
}

#[tokio::test(start_paused = true)]
async fn duplex_normal_exchange_and_ping() {
    let (mut trigger, emulator) = duplex(two_answers(), 50);
    let outcome = trigger.fire(request()).await.unwrap();
    assert_two_answers(&outcome);
    assert_eq!(emulator.stats().last_request, Some((0x0B0B, 1000)));
    let clock = trigger.ping(0xFEED).await.unwrap();
    assert!(clock >= crate::trigger::emulator::CONTROLLER_CLOCK_BASE_US);
    assert_eq!(trigger.stats().exchanges, 2);
    assert_eq!(emulator.stats().pings, 1);
}

#[tokio::test(start_paused = true)]
async fn duplex_silent_controller_times_out_then_late_reply_is_stale() {
    let slow = EmulatorConfig {
        reply_delay: Duration::from_millis(80),
        ..two_answers()
    };
    let (mut trigger, emulator) = duplex(slow, 50);
    let err = trigger.fire(request()).await.unwrap_err();
    assert!(
        matches!(err, TriggerError::Timeout { ref device, waited_s } if device == "duplex" && waited_s == 0.05),
        "{err}"
    );
    emulator.set_config(two_answers());
    // The late reply to the first request arrives during this exchange and is ignored.
    tokio::time::sleep(Duration::from_millis(40)).await;
    let outcome = trigger.fire(request()).await.unwrap();
    assert_two_answers(&outcome);
    assert_eq!(
        trigger.stats().stale,
        3,
        "two answers and a shutter of the old exchange"
    );

    emulator.set_config(EmulatorConfig {
        silent: true,
        ..two_answers()
    });
    assert!(matches!(
        trigger.fire(request()).await,
        Err(TriggerError::Timeout { .. })
    ));
    assert!(matches!(
        trigger.ping(1).await,
        Err(TriggerError::Timeout { .. })
    ));
}

#[tokio::test(start_paused = true)]
async fn duplex_lost_shutter_times_out_and_stale_frames_are_skipped() {
    let lost = EmulatorConfig {
        drop_frames: vec![2],
        ..two_answers()
    };
    let (mut trigger, emulator) = duplex(lost, 50);
    assert!(matches!(
        trigger.fire(request()).await,
        Err(TriggerError::Timeout { .. })
    ));
    emulator.set_config(EmulatorConfig {
        stale_frame_first: true,
        drop_frames: vec![1],
        ..two_answers()
    });
    let outcome = trigger.fire(request()).await.unwrap();
    assert_eq!(outcome.answers.len(), 1);
    let stats = trigger.stats();
    assert_eq!((stats.stale, stats.missing_answers), (1, 1));
}

#[tokio::test]
async fn pty_normal_exchange() {
    let (mut trigger, emulator, _) = pty(two_answers(), 2000);
    for _ in 0..3 {
        assert_two_answers(&trigger.fire(request()).await.unwrap());
    }
    assert_eq!(emulator.stats().requests, 3);
    assert_eq!(trigger.stats().corrupted, 0);
}

#[tokio::test]
async fn pty_silent_controller_times_out() {
    let silent = EmulatorConfig {
        silent: true,
        ..two_answers()
    };
    let (mut trigger, emulator, name) = pty(silent, 20);
    let err = trigger.fire(request()).await.unwrap_err();
    assert!(
        matches!(err, TriggerError::Timeout { ref device, .. } if *device == name),
        "{err}"
    );
    assert_eq!(
        emulator.stats().requests,
        1,
        "the request did reach the controller"
    );
}

#[tokio::test]
async fn pty_garbage_before_and_among_frames_is_skipped() {
    let noisy = EmulatorConfig {
        garbage_before: vec![0x13, 0x37, 0xFF, 0x00, 0x42, 0x99],
        garbage_between: vec![0xAA, 0x00, 0x55, 0x01],
        ..two_answers()
    };
    let (mut trigger, _emulator, _) = pty(noisy, 2000);
    assert_two_answers(&trigger.fire(request()).await.unwrap());
    assert!(trigger.stats().corrupted >= 3, "{:?}", trigger.stats());
}

#[tokio::test]
async fn pty_corrupted_frame_is_ignored_counted_and_the_next_good_frame_used() {
    let corrupt = EmulatorConfig {
        corrupt_frames: vec![0],
        ..two_answers()
    };
    let (mut trigger, emulator, _) = pty(corrupt, 2000);
    let outcome = trigger.fire(request()).await.unwrap();
    let codes: Vec<u16> = outcome.answers.iter().map(|a| a.landmark_code).collect();
    assert_eq!(codes, [0x22]);
    let stats = trigger.stats();
    assert_eq!((stats.corrupted, stats.missing_answers), (1, 1));
    emulator.set_config(two_answers());
    assert_two_answers(&trigger.fire(request()).await.unwrap());
}

#[tokio::test]
async fn pty_controller_error_is_reported_with_code_and_text() {
    let failing = EmulatorConfig {
        error: Some((2, "exposure too long".into())),
        ..two_answers()
    };
    let (mut trigger, _emulator, name) = pty(failing, 2000);
    let err = trigger.fire(request()).await.unwrap_err();
    let text = err.to_string();
    assert!(
        matches!(err, TriggerError::Controller { code: 2, ref message, .. } if message == "exposure too long")
    );
    assert!(
        text.contains(&name) && text.contains("bad request"),
        "{text}"
    );
}

#[tokio::test]
async fn pty_closed_gives_device_gone_naming_the_path() {
    let (mut trigger, emulator, name) = pty(two_answers(), 2000);
    assert_two_answers(&trigger.fire(request()).await.unwrap());
    emulator.close().await;
    let err = trigger.fire(request()).await.unwrap_err();
    assert!(
        matches!(err, TriggerError::DeviceGone { ref device, .. } if *device == name),
        "{err}"
    );
    assert!(err.to_string().contains(&name));
    assert!(!trigger.is_open());
    // No opener: the next fire says so instead of hanging.
    assert!(matches!(
        trigger.fire(request()).await,
        Err(TriggerError::DeviceGone { .. })
    ));
}

#[tokio::test]
async fn opener_reopens_after_the_device_disappears() {
    let emulators: Arc<Mutex<Vec<EmulatorHandle>>> = Arc::default();
    let spawned = Arc::clone(&emulators);
    let opener: Opener<SerialStream> = Box::new(move || {
        let (master, slave) = SerialStream::pair().map_err(io::Error::from)?;
        spawned
            .lock()
            .unwrap()
            .push(spawn_emulator(master, two_answers()));
        Ok(slave)
    });
    let mut trigger = SerialTrigger::with_opener("/dev/ttyTRIG0", opener, config(2000));
    assert_two_answers(&trigger.fire(request()).await.unwrap());
    let first = emulators.lock().unwrap().pop().unwrap();
    first.close().await;
    let err = trigger.fire(request()).await.unwrap_err();
    assert!(err.to_string().contains("/dev/ttyTRIG0"), "{err}");
    assert_two_answers(&trigger.fire(request()).await.unwrap());
    assert_eq!(trigger.stats().opens, 2);
}

#[tokio::test]
async fn open_failures_name_the_device() {
    let opener: Opener<SerialStream> =
        Box::new(|| Err(io::Error::new(io::ErrorKind::NotFound, "unplugged")));
    let mut trigger = SerialTrigger::with_opener("/dev/ttyTRIG9", opener, config(20));
    let err = trigger.fire(request()).await.unwrap_err();
    assert!(
        matches!(err, TriggerError::Open { ref device, .. } if device == "/dev/ttyTRIG9"),
        "{err}"
    );
    let mut real = SerialTrigger::open("/nonexistent/ttyTRIG", 115_200, config(20));
    let err = real.fire(request()).await.unwrap_err();
    assert!(
        matches!(err, TriggerError::Open { .. })
            && err.to_string().contains("/nonexistent/ttyTRIG"),
        "{err}"
    );
}

#[tokio::test(start_paused = true)]
async fn any_trigger_dispatches_and_sim_outcome_drives_the_emulator() {
    let landmark = IrLandmark {
        code: 0x31,
        position_m: [0.0, 0.0, 3.0],
    };
    let world = IrWorld::new(
        vec![landmark],
        IrWorldConfig {
            miss_probability: 0.0,
            ..IrWorldConfig::default()
        },
        9,
    )
    .unwrap();
    let mut simulated = AnyTrigger::Simulated(world.trigger());
    let simulated_outcome = simulated.fire(request()).await.unwrap();
    assert!(simulated_outcome.lit);

    let (host, controller) = tokio::io::duplex(1024);
    let _emulator = spawn_emulator(
        controller,
        EmulatorConfig::from_outcome(&simulated_outcome, AT),
    );
    let boxed: BoxedPort = Box::new(host);
    let mut serial = AnyTrigger::Serial(SerialTrigger::new("duplex", boxed, config(50)));
    let serial_outcome = serial.fire(request()).await.unwrap();
    assert_eq!(serial_outcome.answers.len(), 1);
    assert!((serial_outcome.shutter_time_s - simulated_outcome.shutter_time_s).abs() < 1e-6);
    let (s, e) = (serial_outcome.answers[0], simulated_outcome.answers[0]);
    assert!(
        (s.flash_start_s - e.flash_start_s).abs() < 1e-6
            && (s.flash_end_s - e.flash_end_s).abs() < 1e-6
    );
}

#[tokio::test]
async fn invalid_request_is_refused_before_anything_is_sent() {
    let (mut trigger, emulator, _) = pty(two_answers(), 2000);
    let bad = TriggerRequest {
        exposure_s: 0.0,
        ..request()
    };
    assert!(matches!(
        trigger.fire(bad).await,
        Err(TriggerError::InvalidRequest {
            field: "exposure_s",
            ..
        })
    ));
    assert_two_answers(&trigger.fire(request()).await.unwrap());
    assert_eq!(emulator.stats().requests, 1);
}

/// Fuzz: whatever bytes a controller sends (garbage, frames of any sequence number, too many
/// answers, errors, an end of stream or silence), a fire or a ping ends with a sane outcome or an
/// error that names the device, never a panic. Fixed-seed runner (ChaCha, constant seed, no
/// failure files), 2000 cases, each on tokio's paused clock so timeouts cost nothing.
mod fuzz;
