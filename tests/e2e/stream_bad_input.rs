//! Bad tokens and bad messages on the edge link: each is refused with a clear
//! status or an `Error` naming the field, and the stream and the filter stay
//! intact.

use asterism::link;
use asterism_proto::v1 as pb;
use pb::edge_link_client::EdgeLinkClient;
use reqwest::StatusCode;
use tokio_stream::wrappers::ReceiverStream;
use tonic::Code;

use crate::harness::{TestApp, ack_of, error_of, pose_of, spawn_app, synth_robot};

#[tokio::test]
async fn unknown_wrong_or_missing_tokens_are_refused() {
    let app = spawn_app().await;
    let map = app.create_demo_map("hall").await;
    let token = app.register("rb-1", "hall").await;
    app.register("rb-2", "hall").await;
    let robot = synth_robot(&map, 1);

    let err = link::open(app.grpc, "rt_not_a_token", robot.hello("rb-1"))
        .await
        .err()
        .expect("refused");
    assert_eq!(err.code(), Code::Unauthenticated, "{err}");

    let err = link::open(app.grpc, &token, robot.hello("rb-2"))
        .await
        .err()
        .expect("refused");
    assert_eq!(
        err.code(),
        Code::PermissionDenied,
        "a robot streams only as itself: {err}"
    );
    assert!(err.message().contains("rb-1"));

    let mut rocking = robot.hello("rb-1");
    rocking.bearing_errors = Some(pb::BearingErrors {
        rocking_sigma_rad: 0.5,
        ..Default::default()
    });
    let err = link::open(app.grpc, &token, rocking)
        .await
        .err()
        .expect("refused");
    assert_eq!(err.code(), Code::InvalidArgument, "{err}");
    assert!(
        err.message()
            .contains("hello.bearing_errors.rocking_sigma_rad"),
        "names the field: {err}"
    );

    let mut reach = robot.hello("rb-1");
    reach.ir_reach = Some(pb::IrReach {
        range_m: 6.0,
        cone_half_angle_rad: 2.0,
    });
    let err = link::open(app.grpc, &token, reach)
        .await
        .err()
        .expect("refused");
    assert_eq!(err.code(), Code::InvalidArgument, "{err}");
    assert!(
        err.message().contains("hello.ir_reach.cone_half_angle_rad"),
        "names the field: {err}"
    );

    let mut client = EdgeLinkClient::connect(format!("http://{}", app.grpc))
        .await
        .unwrap();
    let (tx, rx) = tokio::sync::mpsc::channel(1);
    tx.send(pb::EdgeMessage {
        body: Some(pb::edge_message::Body::Hello(robot.hello("rb-1"))),
    })
    .await
    .unwrap();
    let err = client
        .link(ReceiverStream::new(rx))
        .await
        .expect_err("refused");
    assert_eq!(err.code(), Code::Unauthenticated, "no metadata: {err}");
    app.stop().await;
}

/// Sends `obs` and expects an `Error` on `field` with `code`; returns the ack.
async fn expect_refused(
    session: &mut link::LinkSession,
    obs: pb::Observation,
    field: &str,
    code: &str,
) -> Option<u64> {
    session.observe(obs).await.unwrap();
    let answers = session.answers().await.unwrap();
    let err = error_of(&answers)
        .unwrap_or_else(|| panic!("expected an error on {field}, got {answers:?}"));
    assert_eq!(err.field, field, "{err:?}");
    assert_eq!(err.code, code, "{err:?}");
    assert!(!err.message.is_empty());
    assert!(pose_of(&answers).is_none());
    ack_of(&answers)
}

async fn rest_pose(app: &TestApp) -> serde_json::Value {
    app.get("/v1/robots/rb-1/pose").await.1
}

#[tokio::test]
async fn bad_observations_are_refused_and_leave_stream_and_filter_intact() {
    let app = spawn_app().await;
    let map = app.create_demo_map("hall").await;
    let token = app.register("rb-1", "hall").await;
    let mut robot = synth_robot(&map, 2);
    let mut session = app.link("rb-1", &token, &robot).await;
    let mut good = robot.next_observation();
    for _ in 0..30 {
        session.observe(good.clone()).await.unwrap();
        assert!(pose_of(&session.answers().await.unwrap()).is_some());
        good = robot.next_observation();
    }
    let before = rest_pose(&app).await;
    let next = good.clone();
    let with = |f: &dyn Fn(&mut pb::Observation)| {
        let mut o = next.clone();
        f(&mut o);
        o
    };
    let s = next.seq;
    let cases: Vec<(pb::Observation, &str, &str)> = vec![
        (
            with(&|o| o.wheel_odometry.as_mut().unwrap().x = f64::NAN),
            "wheel_odometry.x",
            "invalid_argument",
        ),
        (
            with(&|o| o.wheel_odometry.as_mut().unwrap().covariance[1] = 5.0),
            "wheel_odometry.covariance",
            "invalid_argument",
        ),
        (
            with(&|o| o.wheel_odometry = None),
            "wheel_odometry",
            "invalid_argument",
        ),
        (
            with(&|o| o.capture_time = None),
            "capture_time",
            "invalid_argument",
        ),
        (
            with(&|o| o.leds[0].bearing_z = -o.leds[0].bearing_z),
            "leds[0].bearing_z",
            "invalid_argument",
        ),
        (
            with(&|o| o.leds[0].bearing_x += 0.5),
            "leds[0].bearing",
            "invalid_argument",
        ),
        (
            with(&|o| o.leds[0].sigma = f64::INFINITY),
            "leds[0].sigma",
            "invalid_argument",
        ),
        (
            with(&|o| o.leds[0].colour = "ultraviolet".into()),
            "leds[0].colour",
            "unknown_colour",
        ),
        (
            with(&|o| o.leds = vec![o.leds[0].clone(); 65]),
            "leds",
            "invalid_argument",
        ),
        (with(&|o| o.seq = 0), "seq", "invalid_argument"),
        (with(&|o| o.seq = s - 1), "seq", "out_of_order"),
        (with(&|o| o.seq = s - 5), "seq", "out_of_order"),
    ];
    for (obs, field, code) in cases {
        expect_refused(&mut session, obs, field, code).await;
    }
    assert_eq!(
        rest_pose(&app).await["x"],
        before["x"],
        "refusals leave the filter untouched"
    );

    // A valid observation still goes through on the same stream.
    let mut good = with(&|o| o.seq = s + 20);
    session.observe(good.clone()).await.unwrap();
    let answers = session.answers().await.unwrap();
    assert!(pose_of(&answers).is_some(), "{answers:?}");
    let five = std::time::Duration::from_secs(5);
    assert_eq!(session.acked_up_to(s + 20, five).await.unwrap(), s + 20);

    // Duplicate of an applied observation.
    expect_refused(&mut session, good.clone(), "seq", "out_of_order").await;

    // Odometry jumping 4 m within one frame is refused; the baseline moves.
    let mut jump = robot.next_observation();
    jump.seq = s + 21;
    jump.wheel_odometry.as_mut().unwrap().x += 4.0;
    let before_jump = rest_pose(&app).await;
    let ack = expect_refused(
        &mut session,
        jump.clone(),
        "wheel_odometry",
        "odometry_jump",
    )
    .await;
    assert!(ack.is_some_and(|a| a <= s + 21));
    assert_eq!(
        session.acked_up_to(s + 21, five).await.unwrap(),
        s + 21,
        "a refused-for-good observation is acknowledged once stored"
    );
    assert_eq!(
        rest_pose(&app).await["x"],
        before_jump["x"],
        "no prediction from the jump"
    );
    good = robot.next_observation();
    good.seq = s + 22;
    good.wheel_odometry.as_mut().unwrap().x += 4.0; // the edge's odometry stays shifted
    session.observe(good).await.unwrap();
    let answers = session.answers().await.unwrap();
    let pose = pose_of(&answers).expect("the stream goes on after a jump");
    let (d, _) = crate::harness::pose_error(&pose, &robot.truth());
    assert!(d < 0.05, "the jump did not move the estimate: {d} m");

    // A second hello on the stream is refused, the stream stays up.
    session
        .send(pb::EdgeMessage {
            body: Some(pb::edge_message::Body::Hello(robot.hello("rb-1"))),
        })
        .await
        .unwrap();
    let answers = session.answers().await.unwrap();
    assert_eq!(error_of(&answers).unwrap().field, "hello");
    app.stop().await;
}

#[tokio::test]
async fn oversize_messages_end_the_stream_with_a_status() {
    let app = spawn_app().await;
    let map = app.create_demo_map("hall").await;
    let token = app.register("rb-1", "hall").await;
    let mut robot = synth_robot(&map, 4);
    let mut session = app.link("rb-1", &token, &robot).await;
    let mut obs = robot.next_observation();
    obs.leds[0].colour = "x".repeat(100_000);
    session.observe(obs).await.unwrap();
    let status = session.answers().await.expect_err("the stream fails");
    assert!(
        matches!(
            status.code(),
            Code::OutOfRange | Code::ResourceExhausted | Code::Internal
        ),
        "{status}"
    );
    // The robot reconnects and goes on.
    let mut session = app.link("rb-1", &token, &robot).await;
    session.observe(robot.next_observation()).await.unwrap();
    assert!(pose_of(&session.answers().await.unwrap()).is_some());
    app.stop().await;
}

#[tokio::test]
async fn a_second_stream_supersedes_the_first_and_replays_are_not_applied_twice() {
    let app = spawn_app().await;
    let map = app.create_demo_map("hall").await;
    let token = app.register("rb-1", "hall").await;
    let mut robot = synth_robot(&map, 6);
    let mut first = app.link("rb-1", &token, &robot).await;
    let mut sent = Vec::new();
    for _ in 0..10 {
        let obs = robot.next_observation();
        sent.push(obs.clone());
        first.observe(obs).await.unwrap();
        first.answers().await.unwrap();
    }
    // Acknowledged once stored.
    let five = std::time::Duration::from_secs(5);
    assert_eq!(first.acked_up_to(10, five).await.unwrap(), 10);
    // The same session reconnects (e.g. after a network drop it noticed late).
    let mut second = app.link("rb-1", &token, &robot).await;
    assert_eq!(
        second.applied, 10,
        "the session's progress is reported first"
    );
    // The old stream is closed by the server at its next message.
    first.observe(robot.next_observation()).await.unwrap();
    let status = first.answers().await.expect_err("superseded");
    assert_eq!(status.code(), Code::Aborted, "{status}");
    // Replaying what was applied already changes nothing.
    let before = rest_pose(&app).await;
    for obs in &sent[5..] {
        let ack = expect_refused(&mut second, obs.clone(), "seq", "out_of_order").await;
        assert_eq!(ack, Some(10));
    }
    assert_eq!(rest_pose(&app).await["x"], before["x"]);
    second.observe(robot.next_observation()).await.unwrap();
    assert!(pose_of(&second.answers().await.unwrap()).is_some());
    app.stop().await;
}

/// One observation stamped 50 minutes ahead (inside `max_clock_skew_s`) no longer blocks a
/// robot: the correctly stamped ones after it are the edge clock going back, and are applied.
/// With the hello's `sent_time`, such a stamp is refused outright, and a sequence number that
/// leaps past 2^63 (or by more than 2^32) cannot end the session.
#[tokio::test]
async fn a_stamp_in_the_future_does_not_freeze_a_robot() {
    let app = spawn_app().await;
    let map = app.create_demo_map("hall").await;
    let token = app.register("rb-1", "hall").await;
    let mut robot = synth_robot(&map, 3);
    let mut session = app.link("rb-1", &token, &robot).await;
    for _ in 0..10 {
        session.observe(robot.next_observation()).await.unwrap();
        assert!(pose_of(&session.answers().await.unwrap()).is_some());
    }
    let mut ahead = robot.next_observation();
    let t = ahead.capture_time.as_mut().unwrap();
    t.seconds += 50 * 60;
    session.observe(ahead).await.unwrap();
    assert!(
        pose_of(&session.answers().await.unwrap()).is_some(),
        "within the server's skew"
    );
    for i in 0..5 {
        session.observe(robot.next_observation()).await.unwrap();
        let answers = session.answers().await.unwrap();
        assert!(
            pose_of(&answers).is_some(),
            "observation {i} after the jump: {answers:?}"
        );
    }
    // Sequence numbers that would end the session are refused, and the session goes on.
    let mut huge = robot.next_observation();
    huge.seq = u64::MAX;
    expect_refused(&mut session, huge, "seq", "invalid_argument").await;
    let mut leap = robot.next_observation();
    leap.seq += 1 << 33;
    expect_refused(&mut session, leap, "seq", "invalid_argument").await;
    session.observe(robot.next_observation()).await.unwrap();
    assert!(pose_of(&session.answers().await.unwrap()).is_some());
    drop(session);

    // A hello with the edge's clock: a stamp a minute ahead of it is refused.
    let mut hello = robot.hello("rb-1");
    hello.session = 77;
    let next = robot.next_observation();
    hello.sent_time = next.capture_time;
    let mut session = link::open(app.grpc, &token, hello)
        .await
        .expect("link opens");
    session.observe(next).await.unwrap();
    assert!(pose_of(&session.answers().await.unwrap()).is_some());
    let mut ahead = robot.next_observation();
    ahead.capture_time.as_mut().unwrap().seconds += 60;
    session.observe(ahead).await.unwrap();
    let answers = session.answers().await.unwrap();
    let err = error_of(&answers).expect("refused");
    assert_eq!(
        (err.field.as_str(), err.code.as_str()),
        ("capture_time", "invalid_argument")
    );
    assert!(err.message.contains("edge_link.max_ahead_s"), "{err:?}");
    session.observe(robot.next_observation()).await.unwrap();
    assert!(pose_of(&session.answers().await.unwrap()).is_some());
    app.stop().await;
}

/// Deleting a robot while it streams ends its stream with UNAVAILABLE, as the proto documents
/// (ABORTED is for a stream superseded by another).
#[tokio::test]
async fn a_robot_deleted_mid_stream_ends_it_with_unavailable() {
    let app = spawn_app().await;
    let map = app.create_demo_map("hall").await;
    let token = app.register("rb-1", "hall").await;
    let mut robot = synth_robot(&map, 4);
    let mut session = app.link("rb-1", &token, &robot).await;
    for _ in 0..3 {
        session.observe(robot.next_observation()).await.unwrap();
        session.answers().await.unwrap();
    }
    let (status, _) = app.delete("/v1/robots/rb-1").await;
    assert_eq!(status, StatusCode::NO_CONTENT);
    let _ = session.observe(robot.next_observation()).await;
    let status = session.answers().await.expect_err("the stream ends");
    assert_eq!(status.code(), Code::Unavailable, "{status}");
    app.stop().await;
}
