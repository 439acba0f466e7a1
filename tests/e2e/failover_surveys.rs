//! A survey recorded by one server and solved on another, both on one PostgreSQL database: the
//! robot streams to the first, which records its frames in batches; the survey is solved on the
//! second the moment the last observation is answered. The solve must wait for the frames
//! the first still holds, so every acknowledged observation is a frame of the survey.

use std::time::Duration;

use asterism_edge::link::{EdgeLink, LinkConfig};
use asterism_server::store::scratch;
use reqwest::Method;
use serde_json::json;

use crate::failover::{register, rest, start};
use crate::harness::synth_robot;

/// Observations streamed while the survey records.
const FRAMES: u64 = 120;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_survey_solved_on_another_server_keeps_every_frame_the_first_recorded() {
    let db = scratch::fresh_database().await;
    let first = start(&db).await;
    let second = start(&db).await;
    let doc = asterism::synth::demo_map("hall", 4, 4, 1.5);
    let token = register(&first, &doc).await;
    let (s, survey) = rest(&second, Method::POST, "/maps/hall/surveys", Some(json!({}))).await;
    assert_eq!(s, 201, "{survey}");
    let id = survey["id"].as_str().unwrap().to_owned();
    // The first server follows the new survey within its sync interval (500 ms).
    tokio::time::sleep(Duration::from_millis(2500)).await;

    let mut robot = synth_robot(&doc, 11);
    let hello = robot.hello("rb");
    let config = LinkConfig::with_servers(vec![format!("http://{}", first.grpc)], &token, hello);
    let link = EdgeLink::spawn(config);
    for _ in 0..FRAMES {
        link.send(robot.next_observation()).await.unwrap();
    }
    // Solved on the second the moment the first answers the last observation: the first's
    // recorder still holds its last batch of frames.
    let mut poses = link.poses.clone();
    let answered = poses.wait_for(|p| p.as_ref().is_some_and(|p| p.seq == FRAMES));
    tokio::time::timeout(Duration::from_secs(10), answered)
        .await
        .expect("the last observation is answered")
        .unwrap();
    let path = format!("/maps/hall/surveys/{id}/solve");
    let (s, solved) = rest(&second, Method::POST, &path, None).await;
    assert_eq!(s, 200, "{solved}");
    assert_eq!(
        solved["frames"], FRAMES,
        "every frame the first server recorded: {solved}"
    );
    assert_eq!(solved["robots"], 1, "{solved}");
    assert!(
        matches!(solved["status"].as_str(), Some("solved" | "failed")),
        "{solved}"
    );
    // The first no longer records it.
    link.send(robot.next_observation()).await.unwrap();
    assert!(link.wait_acked(FRAMES + 1, Duration::from_secs(10)).await);
    tokio::time::sleep(Duration::from_millis(800)).await;
    let (_, after) = rest(
        &first,
        Method::GET,
        &format!("/maps/hall/surveys/{id}"),
        None,
    )
    .await;
    assert_eq!(after["frames"], FRAMES, "{after}");
    link.close(Duration::from_secs(2)).await;
    first.stop().await.unwrap();
    second.stop().await.unwrap();
}
