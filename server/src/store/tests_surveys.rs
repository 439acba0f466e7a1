//! Applying a survey against a real SQLite file and a real PostgreSQL database: only at the map
//! version the caller checked, and only while the survey is solved.

use super::tests::store_with_robot;
use super::*;

/// A survey of map `lab` with status `status`.
fn survey(status: &str) -> SurveyRecord {
    SurveyRecord {
        id: "s-1".into(),
        map_id: "lab".into(),
        status: status.into(),
        reference_ids: vec!["a".into()],
        ceiling_height_m: None,
        created_ns: 1,
        updated_ns: 1,
        result: Some("{}".into()),
        error: None,
    }
}

on_both!(a_survey_applies_only_at_the_expected_map_version_and_while_solved);
async fn a_survey_applies_only_at_the_expected_map_version_and_while_solved(engine: Engine) {
    let (store, _dir) = store_with_robot(engine).await;
    let before = store.get_map("lab").await.unwrap().unwrap();
    let mut proposal = before.doc.clone();
    proposal.landmarks[0].leds[0].x += 0.05;
    store.insert_survey(&survey("failed")).await.unwrap();
    assert_eq!(
        store
            .apply_survey("s-1", &proposal, before.version)
            .await
            .unwrap(),
        SurveyApply::NotSolved
    );
    store
        .finish_survey("s-1", "solved", Some("{}"), None)
        .await
        .unwrap();
    assert_eq!(
        store
            .apply_survey("s-1", &proposal, before.version - 1)
            .await
            .unwrap(),
        SurveyApply::MapChanged {
            version: before.version
        },
        "another version than the caller checked"
    );
    assert_eq!(
        store.get_map("lab").await.unwrap().unwrap().doc,
        before.doc,
        "nothing changed"
    );
    let applied = store
        .apply_survey("s-1", &proposal, before.version)
        .await
        .unwrap();
    assert_eq!(
        applied,
        SurveyApply::Applied {
            version: before.version + 1
        }
    );
    assert_eq!(store.get_map("lab").await.unwrap().unwrap().doc, proposal);
    assert_eq!(
        store.map_version("lab", before.version).await.unwrap(),
        Some(before.doc)
    );
    let s = store.get_survey("lab", "s-1").await.unwrap().unwrap();
    assert_eq!(s.status, "applied");
    assert_eq!(
        store
            .apply_survey("s-1", &proposal, before.version + 1)
            .await
            .unwrap(),
        SurveyApply::NotSolved,
        "a survey is applied once"
    );
}
