//! Storage against a real SQLite file and a real PostgreSQL database (`on_both!`: the same test
//! body on each engine): batches, last poses, retention, places, surveys, leases.

use super::*;
use asterism_model::map::MapDocument;
use std::collections::BTreeMap;

/// A fresh, empty store on `engine` (and the temporary directory of a SQLite file).
pub(super) async fn fresh_store(engine: Engine) -> (Store, Option<tempfile::TempDir>) {
    match engine {
        Engine::Sqlite => {
            let dir = tempfile::tempdir().unwrap();
            let store = Store::open(&dir.path().join("t.db")).await.unwrap();
            (store, Some(dir))
        }
        Engine::Postgres => {
            let url = scratch::fresh_database().await;
            (Store::open(Path::new(&url)).await.unwrap(), None)
        }
    }
}

/// A store on `engine` with map `lab` and robot `rb` on it.
pub(super) async fn store_with_robot(engine: Engine) -> (Store, Option<tempfile::TempDir>) {
    let (store, dir) = fresh_store(engine).await;
    (with_robot(store).await, dir)
}

/// A SQLite store in `dir` with map `lab` and robot `rb` on it.
async fn sqlite_with_robot(dir: &tempfile::TempDir) -> Store {
    with_robot(Store::open(&dir.path().join("t.db")).await.unwrap()).await
}

async fn with_robot(store: Store) -> Store {
    let doc: MapDocument = serde_json::from_value(serde_json::json!({
        "id": "lab", "name": "Lab", "palette": ["red", "green"],
        "landmarks": [{"id": "a", "leds": [
            {"colour": "red", "x": 0.0, "y": 0.0, "z": 2.8},
            {"colour": "green", "x": 0.2, "y": 0.0, "z": 2.8}]}]
    }))
    .unwrap();
    store.insert_map(&doc).await.unwrap();
    let robot = RobotRecord {
        id: "rb".into(),
        name: "Robot".into(),
        map_id: "lab".into(),
        token_hash: "h".into(),
        created_ns: 1,
    };
    store.insert_robot(&robot).await.unwrap();
    store
}

fn pose(robot: &str, stamp_ns: i64, x: f64) -> StoredPose {
    StoredPose {
        robot_id: robot.into(),
        map_id: "lab".into(),
        x,
        y: 2.0,
        theta: 0.5,
        covariance: [1e-4, 0.0, 0.0, 0.0, 1e-4, 0.0, 0.0, 0.0, 1e-3],
        stamp_ns,
        status: "tracking".into(),
        last_fix_ns: Some(stamp_ns),
        link: Some(LinkState {
            session: 9,
            last_seq: 4,
            odom_stamp_ns: stamp_ns,
            odom: [0.1, 0.2, 0.3],
            odom_cov: [0.0; 9],
        }),
        camera_tilt: None,
    }
}

on_both!(batches_write_history_and_last_poses_and_skip_unknown_robots);
async fn batches_write_history_and_last_poses_and_skip_unknown_robots(engine: Engine) {
    let (store, _dir) = store_with_robot(engine).await;
    let rows: Vec<StoredPose> = (0..1200).map(|i| pose("rb", 1_000 + i, i as f64)).collect();
    let ghost = pose("deleted-robot", 5, 0.0);
    let mut history = rows.clone();
    history.push(ghost.clone());
    store
        .write_pose_batch(&history, &[rows[1199].clone(), ghost])
        .await
        .unwrap();
    let all = store.trajectory("rb", 0, i64::MAX, 10_000).await.unwrap();
    assert_eq!(all.len(), 1200, "chunked multi-row inserts keep every row");
    let expected = StoredPose {
        link: None,
        camera_tilt: None,
        last_fix_ns: None,
        ..rows[0].clone()
    };
    assert_eq!(
        all[0], expected,
        "history rows carry the pose, not the session"
    );
    let last = store.last_poses().await.unwrap();
    assert_eq!(
        last,
        vec![rows[1199].clone()],
        "only known robots; link state kept"
    );
    let window = store.trajectory("rb", 1_100, 1_104, 3).await.unwrap();
    assert_eq!(
        window.iter().map(|p| p.stamp_ns).collect::<Vec<_>>(),
        [1_100, 1_101, 1_102]
    );
}

on_both!(the_learned_camera_tilt_is_kept_with_the_last_pose_until_a_new_one_comes);
async fn the_learned_camera_tilt_is_kept_with_the_last_pose_until_a_new_one_comes(engine: Engine) {
    let (store, _dir) = store_with_robot(engine).await;
    let tilt = asterism_localize::locate::tilt::TiltState {
        info: [4.0e6, -1.0e5, 3.0e6],
        weighted: [1.1e3, -2.3e3],
        frames: 417,
        last_pose: Some([1.25, -0.5, 3.0]),
        mount: Some([0.1, -0.05, 0.42, 0.003, -0.002, std::f64::consts::FRAC_PI_2]),
    };
    let with_tilt = StoredPose {
        camera_tilt: Some(tilt),
        ..pose("rb", 10, 1.0)
    };
    store.write_pose_batch(&[], &[with_tilt]).await.unwrap();
    assert_eq!(store.last_poses().await.unwrap()[0].camera_tilt, Some(tilt));
    // A later row without one (self-calibration off) leaves it; a new one replaces it.
    store
        .write_pose_batch(&[], &[pose("rb", 11, 2.0)])
        .await
        .unwrap();
    let last = store.last_poses().await.unwrap().remove(0);
    assert_eq!(
        (last.x, last.camera_tilt),
        (2.0, Some(tilt)),
        "exact round trip"
    );
    let newer = asterism_localize::locate::tilt::TiltState {
        frames: 418,
        ..tilt
    };
    let row = StoredPose {
        camera_tilt: Some(newer),
        ..pose("rb", 12, 3.0)
    };
    store.write_pose_batch(&[], &[row]).await.unwrap();
    assert_eq!(
        store.last_poses().await.unwrap()[0].camera_tilt,
        Some(newer)
    );
}

on_both!(retention_prunes_only_old_rows);
async fn retention_prunes_only_old_rows(engine: Engine) {
    let (store, _dir) = store_with_robot(engine).await;
    let rows: Vec<StoredPose> = (0..10).map(|i| pose("rb", i * 100, 0.0)).collect();
    store.write_pose_batch(&rows, &[]).await.unwrap();
    assert_eq!(store.prune_history(500).await.unwrap(), 5);
    let left = store.trajectory("rb", 0, i64::MAX, 100).await.unwrap();
    assert_eq!(left.first().unwrap().stamp_ns, 500);
    assert_eq!(left.len(), 5);
}

on_both!(deleting_a_robot_removes_its_poses_and_a_map_in_use_stays);
async fn deleting_a_robot_removes_its_poses_and_a_map_in_use_stays(engine: Engine) {
    let (store, _dir) = store_with_robot(engine).await;
    assert!(matches!(
        store.delete_map("lab").await,
        Err(StoreError::InUse(_))
    ));
    store
        .write_pose_batch(&[pose("rb", 1, 0.0)], &[pose("rb", 1, 0.0)])
        .await
        .unwrap();
    store.delete_robot("rb").await.unwrap();
    assert!(store.last_poses().await.unwrap().is_empty());
    assert!(
        store
            .trajectory("rb", 0, i64::MAX, 10)
            .await
            .unwrap()
            .is_empty()
    );
    store.delete_map("lab").await.unwrap();
    assert!(matches!(
        store.delete_robot("rb").await,
        Err(StoreError::NotFound)
    ));
}

fn place(id: &str) -> PlaceRecord {
    PlaceRecord {
        map_id: "lab".into(),
        id: id.into(),
        name: format!("Room {id}"),
        landmarks: vec!["a".into()],
        region: Some(vec![[0.0, 0.0], [6.0, 0.0], [6.0, 6.0]]),
        created_ns: 5,
        updated_ns: 5,
    }
}

on_both!(places_adjacency_samples_and_vocabularies_round_trip);
async fn places_adjacency_samples_and_vocabularies_round_trip(engine: Engine) {
    let (store, _dir) = store_with_robot(engine).await;
    store.put_place(&place("lobby"), false).await.unwrap();
    store.put_place(&place("robot-lab"), false).await.unwrap();
    assert!(matches!(
        store.put_place(&place("lobby"), false).await,
        Err(StoreError::Exists)
    ));
    let mut ghost = place("x");
    ghost.map_id = "no-map".into();
    assert!(matches!(
        store.put_place(&ghost, false).await,
        Err(StoreError::NotFound)
    ));
    let mut renamed = place("lobby");
    renamed.name = "Lobby".into();
    renamed.region = None;
    store.put_place(&renamed, true).await.unwrap();
    assert_eq!(
        store.get_place("lab", "lobby").await.unwrap(),
        Some(renamed)
    );
    assert!(matches!(
        store.put_place(&place("gone"), true).await,
        Err(StoreError::NotFound)
    ));

    let edge = ("robot-lab".to_string(), "lobby".to_string());
    store
        .set_adjacency("lab", &[edge.clone(), edge.clone()])
        .await
        .unwrap();
    assert_eq!(
        store.adjacency("lab").await.unwrap(),
        vec![("lobby".into(), "robot-lab".into())]
    );
    let bad = store
        .set_adjacency("lab", &[("lobby".into(), "attic".into())])
        .await;
    assert!(matches!(bad, Err(StoreError::InUse(_))), "{bad:?}");
    assert_eq!(
        store.adjacency("lab").await.unwrap().len(),
        1,
        "a failed change leaves the edges"
    );

    store
        .insert_vocabulary("v1", "{\"id\":\"v1\"}", 7)
        .await
        .unwrap();
    assert!(matches!(
        store.insert_vocabulary("v1", "{}", 8).await,
        Err(StoreError::Exists)
    ));
    let counts: BTreeMap<u32, u32> = [(3, 2), (9, 1)].into();
    let n = store
        .add_samples("lab", "lobby", "v1", &[counts.clone(), counts.clone()], 9)
        .await
        .unwrap();
    assert_eq!(n, 2);
    assert!(matches!(
        store
            .add_samples("lab", "attic", "v1", std::slice::from_ref(&counts), 9)
            .await,
        Err(StoreError::NotFound)
    ));
    let samples = store.samples("lab", "v1").await.unwrap();
    assert_eq!(samples.len(), 2);
    assert_eq!(samples[0].counts, counts);
    assert_eq!(
        store.list_vocabularies().await.unwrap(),
        vec![("v1".into(), 7)]
    );

    store.delete_place("lab", "lobby").await.unwrap();
    assert!(
        store.adjacency("lab").await.unwrap().is_empty(),
        "edges go with the place"
    );
    assert!(
        store.samples("lab", "v1").await.unwrap().is_empty(),
        "samples too"
    );
    store.delete_vocabulary("v1").await.unwrap();
    assert!(store.vocabulary("v1").await.unwrap().is_none());
}

on_both!(pages_follow_their_cursors_through_rows_of_equal_stamps);
async fn pages_follow_their_cursors_through_rows_of_equal_stamps(engine: Engine) {
    let (store, _dir) = store_with_robot(engine).await;
    // Seven rows, three of them at one stamp.
    let stamps = [10, 20, 20, 20, 30, 40, 50];
    let rows: Vec<StoredPose> = stamps
        .iter()
        .enumerate()
        .map(|(i, &t)| pose("rb", t, i as f64))
        .collect();
    store.write_pose_batch(&rows, &[]).await.unwrap();
    let mut after = None;
    let mut seen = Vec::new();
    loop {
        let page = store
            .trajectory_page("rb", 0, i64::MAX, after, 2)
            .await
            .unwrap();
        if page.is_empty() {
            break;
        }
        assert!(page.len() <= 2);
        seen.extend(page.iter().map(|(_, p)| p.x));
        after = page.last().map(|(c, _)| *c);
    }
    assert_eq!(
        seen,
        [0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0],
        "no row skipped or repeated"
    );
    let window = store
        .trajectory_page("rb", 20, 40, None, 100)
        .await
        .unwrap();
    assert_eq!(window.len(), 5, "the time window still applies");
}

#[test]
fn cursors_round_trip_and_refuse_anything_else() {
    let c = HistoryCursor {
        stamp_ns: 1_800_000_000_000_000_000,
        row: 42,
    };
    let text = c.encode();
    assert_eq!(text.len(), 32);
    assert_eq!(HistoryCursor::decode(&text), Some(c));
    assert_eq!(HistoryCursor::decode("not a cursor"), None);
    assert_eq!(HistoryCursor::decode(&text[..30]), None);
}

#[cfg(unix)]
#[tokio::test]
async fn a_new_database_file_is_readable_by_its_owner_only() {
    use std::os::unix::fs::PermissionsExt;
    let dir = tempfile::tempdir().unwrap();
    let store = sqlite_with_robot(&dir).await;
    for name in ["t.db", "t.db-wal", "t.db-shm"] {
        let path = dir.path().join(name);
        if let Ok(meta) = std::fs::metadata(&path) {
            assert_eq!(meta.permissions().mode() & 0o777, 0o600, "{name}");
        } else {
            assert_ne!(name, "t.db", "the database exists");
        }
    }
    store.close().await;
    // An existing file keeps its mode (the operator's choice).
    let path = dir.path().join("shared.db");
    std::fs::write(&path, b"").unwrap();
    std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o640)).unwrap();
    Store::open(&path).await.unwrap().close().await;
    assert_eq!(
        std::fs::metadata(&path).unwrap().permissions().mode() & 0o777,
        0o640
    );
}

on_both!(landmark_edits_write_one_landmark_and_bump_the_version);
async fn landmark_edits_write_one_landmark_and_bump_the_version(engine: Engine) {
    use asterism_model::map::{Landmark, Led};
    let (store, _dir) = store_with_robot(engine).await;
    let led = |colour: &str, x: f64| Led {
        colour: colour.into(),
        x,
        y: 1.0,
        z: 2.8,
    };
    let b = Landmark {
        id: "b".into(),
        leds: vec![led("green", 1.0), led("red", 1.2)],
    };
    assert_eq!(
        store
            .edit_landmark("lab", LandmarkEdit::Add(&b))
            .await
            .unwrap(),
        2
    );
    assert!(matches!(
        store.edit_landmark("lab", LandmarkEdit::Add(&b)).await,
        Err(StoreError::Exists)
    ));
    let mut a = Landmark {
        id: "a".into(),
        leds: vec![led("red", 5.0), led("green", 5.2), led("red", 5.1)],
    };
    a.leds[2].y = 1.1;
    assert_eq!(
        store
            .edit_landmark("lab", LandmarkEdit::Replace(&a))
            .await
            .unwrap(),
        3
    );
    let record = store.get_map("lab").await.unwrap().unwrap();
    assert_eq!(record.version, 3);
    // The replaced landmark keeps its place before the added one; its LEDs are the new ones.
    assert_eq!(record.doc.landmarks, vec![a.clone(), b.clone()]);
    let ghost = Landmark {
        id: "zz".into(),
        leds: b.leds.clone(),
    };
    for edit in [LandmarkEdit::Replace(&ghost), LandmarkEdit::Delete("zz")] {
        assert!(matches!(
            store.edit_landmark("lab", edit).await,
            Err(StoreError::NotFound)
        ));
    }
    assert!(matches!(
        store.edit_landmark("nowhere", LandmarkEdit::Add(&b)).await,
        Err(StoreError::NotFound)
    ));
    store
        .edit_landmark("lab", LandmarkEdit::Delete("a"))
        .await
        .unwrap();
    let record = store.get_map("lab").await.unwrap().unwrap();
    assert_eq!((record.version, record.doc.landmarks), (4, vec![b]));
}

#[tokio::test]
async fn a_checkpoint_beside_the_writer_copies_the_whole_wal() {
    let dir = tempfile::tempdir().unwrap();
    let store = sqlite_with_robot(&dir).await;
    let (wal, done) = store.checkpoint().await.unwrap();
    assert!(wal > 0, "the map and robot are in the WAL");
    assert_eq!(done, wal, "nothing holds the WAL back");
    // What is written after it, the next one copies.
    let rows: Vec<StoredPose> = (0..10).map(|i| pose("rb", 1_000 + i, i as f64)).collect();
    store.write_pose_batch(&rows, &rows[9..]).await.unwrap();
    let (wal2, done2) = store.checkpoint().await.unwrap();
    assert_eq!(done2, wal2);
    assert!(wal2 > 0);
}

on_both!(a_place_model_import_replaces_all_of_the_old_one_or_nothing);
async fn a_place_model_import_replaces_all_of_the_old_one_or_nothing(engine: Engine) {
    let (store, _dir) = store_with_robot(engine).await;
    store.insert_vocabulary("v1", "{}", 7).await.unwrap();
    let counts = BTreeMap::from([(3u32, 2u32)]);
    let pair = |a: &str, b: &str| (a.to_string(), b.to_string());
    let old = [place("lobby"), place("dock")];
    let edges = [pair("lobby", "dock")];
    let samples = [("lobby", "v1", &counts), ("dock", "v1", &counts)];
    store
        .import_place_model("lab", &old, &edges, &samples, 9)
        .await
        .unwrap();
    // A model whose last sample names an unknown vocabulary is refused whole.
    let new = [place("attic")];
    let bad = [("attic", "v1", &counts), ("attic", "nope", &counts)];
    let refused = store.import_place_model("lab", &new, &[], &bad, 10).await;
    assert!(matches!(refused, Err(StoreError::InUse(_))), "{refused:?}");
    let ids = |places: Vec<PlaceRecord>| places.into_iter().map(|p| p.id).collect::<Vec<_>>();
    assert_eq!(
        ids(store.list_places("lab").await.unwrap()),
        ["dock", "lobby"]
    );
    assert_eq!(
        store.adjacency("lab").await.unwrap(),
        [pair("dock", "lobby")]
    );
    assert_eq!(store.samples("lab", "v1").await.unwrap().len(), 2);
    // A good one replaces places, edges and samples together; an unknown map changes nothing.
    store
        .import_place_model("lab", &new, &[], &bad[..1], 11)
        .await
        .unwrap();
    assert_eq!(ids(store.list_places("lab").await.unwrap()), ["attic"]);
    assert!(store.adjacency("lab").await.unwrap().is_empty());
    let samples = store.samples("lab", "v1").await.unwrap();
    assert_eq!((samples.len(), samples[0].place_id.as_str()), (1, "attic"));
    let mut elsewhere = place("x");
    elsewhere.map_id = "no-map".into();
    let gone = store
        .import_place_model("no-map", &[elsewhere], &[], &[], 12)
        .await;
    assert!(matches!(gone, Err(StoreError::NotFound)), "{gone:?}");
}
