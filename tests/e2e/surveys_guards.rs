//! Surveys that cannot silently corrupt a map: a simulated robot drives the static lab's first
//! row (its two nearest rows of landmarks in view) while a survey records, and the answers of
//! `solve` and `apply` are checked where a proposal would be wrong — a reference never seen, no
//! references over a map with landmarks, a map changed since the solve, a proposal adding a copy
//! of a landmark — and where it is right (no references over a map without landmarks).

use asterism_edge::sim::scenario::Scenario;
use asterism_model::map::MapDocument;
use reqwest::StatusCode;
use serde_json::{Value, json};

use crate::harness::{TestApp, spawn_app};
use crate::surveys::{drive_as, scenario};

/// The static lab, lamps off, its robot driving the first row (y = 0.6 m) east: it sees the
/// landmarks of the rows at y = 0.6 and 1.8 m, and none of the others.
fn first_row() -> Scenario {
    let mut s = scenario();
    s.robot.waypoints = vec![[5.7, 0.6]];
    s
}

/// Creates `doc`, registers `robot` on it, starts a survey with `start` as its body, drives the
/// first row as `robot` and solves; returns the survey's path and the solve's answer.
async fn survey_once(app: &TestApp, doc: &Value, robot: &str, start: Value) -> (String, Value) {
    let map = doc["id"].as_str().unwrap();
    if app.get(&format!("/v1/maps/{map}")).await.0 == StatusCode::NOT_FOUND {
        let (status, body) = app.post("/v1/maps", doc).await;
        assert_eq!(status, StatusCode::CREATED, "{body}");
    }
    let token = app.register(robot, map).await;
    let (status, survey) = app.post(&format!("/v1/maps/{map}/surveys"), &start).await;
    assert_eq!(status, StatusCode::CREATED, "{survey}");
    let path = format!("/v1/maps/{map}/surveys/{}", survey["id"].as_str().unwrap());
    drive_as(app, &first_row(), robot, &token).await;
    let (status, solved) = app.post(&format!("{path}/solve"), &json!({})).await;
    assert_eq!(status, StatusCode::OK, "{solved}");
    (path, solved)
}

/// Solves the survey at `path` again from its recorded frames; returns the answer, solved.
async fn solve_again(app: &TestApp, path: &str) -> Value {
    let (status, solved) = app.post(&format!("{path}/solve"), &json!({})).await;
    assert_eq!(status, StatusCode::OK, "{solved}");
    assert_eq!(solved["status"], "solved", "{}", solved["error"]);
    solved
}

/// `doc` as JSON with landmark `id` moved `dx` metres east (the site keeps it where it was).
fn shifted_east(doc: &MapDocument, id: &str, dx: f64) -> Value {
    let mut doc = doc.clone();
    for l in doc.landmarks.iter_mut().filter(|l| l.id == id) {
        l.leds.iter_mut().for_each(|d| d.x += dx);
    }
    serde_json::to_value(doc).unwrap()
}

/// The message of an error answer.
fn message(body: &Value) -> &str {
    body["error"]["message"].as_str().unwrap_or_default()
}

/// The id of the one landmark a proposal adds with these colours, sorted.
fn added_with_colours(result: &Value, colours: &[&str]) -> String {
    let added: Vec<&str> = result["changes"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|c| c["change"] == "added")
        .map(|c| c["landmark"].as_str().unwrap())
        .collect();
    let found: Vec<String> = result["map"]["landmarks"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|l| added.contains(&l["id"].as_str().unwrap()))
        .filter(|l| {
            let mut c: Vec<&str> = l["leds"]
                .as_array()
                .unwrap()
                .iter()
                .map(|d| d["colour"].as_str().unwrap())
                .collect();
            c.sort_unstable();
            c == colours
        })
        .map(|l| l["id"].as_str().unwrap().to_owned())
        .collect();
    assert_eq!(
        found.len(),
        1,
        "one added landmark of {colours:?}: {result}"
    );
    found[0].clone()
}

/// The ids of a map document's landmarks.
fn ids(doc: &Value) -> Vec<String> {
    doc["landmarks"]
        .as_array()
        .unwrap()
        .iter()
        .map(|l| l["id"].as_str().unwrap().to_owned())
        .collect()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_survey_that_never_saw_its_reference_fails_and_one_without_references_is_not_applied_over_the_map()
 {
    let app = spawn_app().await;
    let doc = serde_json::to_value(&scenario().map_document).unwrap();
    // scl-25 hangs at (5.4, 5.4): the first row never has it in view.
    let (path, solved) = survey_once(&app, &doc, "row-a", json!({"references": ["scl-25"]})).await;
    assert_eq!(solved["status"], "failed", "{solved}");
    let why = solved["error"].as_str().unwrap();
    assert!(
        why.contains("`scl-25`") && why.contains("start frame"),
        "{why}"
    );
    assert_eq!(solved["result"], Value::Null, "no proposal to apply");
    let (status, body) = app.post(&format!("{path}/apply"), &json!({})).await;
    assert_eq!(status, StatusCode::CONFLICT, "{body}");
    assert!(message(&body).contains("is failed"), "{body}");

    // Without references the survey is solved as asked, in the robot's start frame, but it is
    // not applied over the lab's landmarks, whose frame it does not share.
    let (path, solved) = survey_once(&app, &doc, "row-b", json!({})).await;
    assert_eq!(solved["status"], "solved", "{}", solved["error"]);
    assert_eq!(solved["result"]["anchored_to"], json!([]));
    let (status, body) = app.post(&format!("{path}/apply"), &json!({})).await;
    assert_eq!(status, StatusCode::CONFLICT, "{body}");
    assert!(
        message(&body).contains("without references") && message(&body).contains("25 landmarks"),
        "{body}"
    );
    let (_, map) = app.get("/v1/maps/lab").await;
    assert_eq!(map["landmarks"], doc["landmarks"], "the map is as it was");
    app.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_survey_without_references_of_a_map_without_landmarks_is_applied() {
    let app = spawn_app().await;
    let mut doc = serde_json::to_value(&scenario().map_document).unwrap();
    doc["landmarks"] = json!([]);
    let (path, solved) = survey_once(&app, &doc, "row", json!({})).await;
    assert_eq!(solved["status"], "solved", "{}", solved["error"]);
    let result = &solved["result"];
    assert_eq!(result["map_version"], 1, "{result}");
    let surveyed = ids(&result["map"]);
    assert!(surveyed.len() >= 8, "two rows of landmarks: {surveyed:?}");
    // The lab repeats colour signatures (25 landmarks, 20 multisets of 3 of 4 colours) but not
    // shapes with colours: every surveyed landmark is new and none repeats another.
    assert!(
        result["changes"]
            .as_array()
            .unwrap()
            .iter()
            .all(|c| c["change"] == "added"),
        "{result}"
    );
    let (status, applied) = app.post(&format!("{path}/apply"), &json!({})).await;
    assert_eq!(status, StatusCode::OK, "{applied}");
    assert_eq!(applied["version"], 2, "{applied}");
    let (_, map) = app.get("/v1/maps/lab").await;
    assert_eq!(ids(&map), surveyed);
    app.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn apply_refuses_a_proposal_solved_against_an_older_map_and_one_adding_a_copy_of_a_landmark()
{
    let app = spawn_app().await;
    // The map has scl-06 0.6 m east of where it hangs: the survey finds it where it is, too far
    // from the map's entry to take its name, so the proposal adds it as a new landmark and keeps
    // the map's entry, not seen, beside it.
    let doc = shifted_east(&scenario().map_document, "scl-06", 0.6);
    let (path, solved) = survey_once(&app, &doc, "row", json!({"references": ["scl-01"]})).await;
    assert_eq!(solved["status"], "solved", "{}", solved["error"]);
    assert_eq!(solved["result"]["anchored_to"], json!(["scl-01"]));

    // A landmark added after the solve: applying the proposal would drop it.
    let late = json!({"id": "late", "leds": [
        {"colour": "red", "x": 5.4, "y": 6.6, "z": 2.8},
        {"colour": "yellow", "x": 5.5, "y": 6.6, "z": 2.8}]});
    let (status, body) = app.post("/v1/maps/lab/landmarks", &late).await;
    assert_eq!(status, StatusCode::CREATED, "{body}");
    let (status, body) = app.post(&format!("{path}/apply"), &json!({})).await;
    assert_eq!(status, StatusCode::CONFLICT, "{body}");
    assert!(
        message(&body).contains("version 1") && message(&body).contains("version 2"),
        "{body}"
    );
    let (_, map) = app.get("/v1/maps/lab").await;
    assert!(
        ids(&map).contains(&"late".to_owned()),
        "nothing was applied"
    );
    assert_eq!(
        solved["result"]["map_version"], 1,
        "the version the solve saw"
    );

    // Solved again, the proposal keeps `late`, but it holds scl-06 twice.
    let solved = solve_again(&app, &path).await;
    let result = &solved["result"];
    assert_eq!(result["map_version"], 2);
    assert!(ids(&result["map"]).contains(&"late".to_owned()));
    let copy = added_with_colours(result, &["blue", "green", "green"]);
    let (status, body) = app.post(&format!("{path}/apply"), &json!({})).await;
    assert_eq!(status, StatusCode::CONFLICT, "{body}");
    let text = message(&body);
    assert!(
        text.contains(&format!("`{copy}` repeats `scl-06`"))
            && text.contains("[blue, green, green]"),
        "{body}"
    );

    // With the stale entry deleted and the survey solved again, the proposal applies.
    let (status, _) = app.delete("/v1/maps/lab/landmarks/scl-06").await;
    assert_eq!(status, StatusCode::NO_CONTENT);
    let solved = solve_again(&app, &path).await;
    let (status, applied) = app.post(&format!("{path}/apply"), &json!({})).await;
    assert_eq!(status, StatusCode::OK, "{applied}");
    assert_eq!(
        (&applied["previous_version"], &applied["version"]),
        (&json!(3), &json!(4))
    );
    let kept = ids(&applied["map"]);
    assert!(
        kept.contains(&"late".to_owned()) && !kept.contains(&"scl-06".to_owned()),
        "{kept:?}"
    );
    added_with_colours(&solved["result"], &["blue", "green", "green"]);
    app.stop().await;
}
