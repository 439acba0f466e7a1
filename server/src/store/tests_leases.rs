//! Robot leases and servers on both engines: taking, renewing, lapsing, releasing, fencing,
//! PostgreSQL's liveness locks, and the notes of servers that stored a solving survey's frames.

use super::tests::store_with_robot;
use super::*;
use sqlx::Connection;

const S: i64 = 1_000_000_000;

async fn with_robots(engine: Engine) -> (Store, Option<tempfile::TempDir>) {
    let (store, dir) = store_with_robot(engine).await;
    for id in ["r1", "r2"] {
        let robot = RobotRecord {
            id: id.into(),
            name: id.into(),
            map_id: "lab".into(),
            token_hash: format!("hash-{id}"),
            created_ns: 1,
        };
        store.insert_robot(&robot).await.unwrap();
    }
    for id in ["A", "B"] {
        let server = ServerRecord {
            id: id.into(),
            name: "host".into(),
            grpc_addr: "127.0.0.1:1".into(),
            lock_key: None,
            started_ns: 0,
            heartbeat_ns: 0,
            stopped_ns: None,
        };
        store.register_server(&server).await.unwrap();
    }
    (store, dir)
}

on_both!(a_lease_is_taken_renewed_refused_and_taken_over_after_it_lapses);
async fn a_lease_is_taken_renewed_refused_and_taken_over_after_it_lapses(engine: Engine) {
    let (store, _dir) = with_robots(engine).await;
    let taken = store
        .acquire_lease("r1", "A", 10 * S, 20 * S)
        .await
        .unwrap();
    assert_eq!(
        taken,
        Acquired::Taken {
            epoch: 1,
            from: None
        }
    );
    assert_eq!(
        store
            .acquire_lease("r1", "A", 11 * S, 21 * S)
            .await
            .unwrap(),
        Acquired::Renewed
    );
    let Acquired::Held(held) = store
        .acquire_lease("r1", "B", 12 * S, 22 * S)
        .await
        .unwrap()
    else {
        panic!("B must not take A's live lease");
    };
    assert_eq!(
        (held.owner.as_str(), held.expires_ns, held.epoch),
        ("A", 21 * S, 1)
    );
    assert_eq!(
        store.heartbeat("A", 13 * S, 23 * S).await.unwrap(),
        vec!["r1"]
    );
    // A stops renewing: at 24 s the lease has lapsed and B takes it over.
    let over = store
        .acquire_lease("r1", "B", 24 * S, 34 * S)
        .await
        .unwrap();
    assert_eq!(
        over,
        Acquired::Taken {
            epoch: 2,
            from: Some("A".into())
        }
    );
    assert!(
        store
            .heartbeat("A", 25 * S, 35 * S)
            .await
            .unwrap()
            .is_empty(),
        "A lost it"
    );
    assert!(
        !store.release_lease("r1", "A").await.unwrap(),
        "only the holder releases"
    );
    // B releases: it lapses at once, and B taking it again knows nobody held it meanwhile.
    assert!(store.release_lease("r1", "B").await.unwrap());
    assert!(
        store
            .heartbeat("B", 26 * S, 36 * S)
            .await
            .unwrap()
            .is_empty(),
        "released stays released"
    );
    assert_eq!(
        store
            .acquire_lease("r1", "B", 27 * S, 37 * S)
            .await
            .unwrap(),
        Acquired::Renewed
    );
    assert!(store.release_lease("r1", "B").await.unwrap());
    let back = store
        .acquire_lease("r1", "A", 28 * S, 38 * S)
        .await
        .unwrap();
    assert_eq!(
        back,
        Acquired::Taken {
            epoch: 3,
            from: Some("B".into())
        }
    );
    // A robot that does not exist has no lease to take.
    assert!(
        store
            .acquire_lease("ghost", "A", 28 * S, 38 * S)
            .await
            .is_err()
    );
    let all = store.leases().await.unwrap();
    assert_eq!(all.len(), 1);
    assert_eq!(
        (all[0].robot_id.as_str(), all[0].owner.as_str()),
        ("r1", "A")
    );
}

on_both!(a_stopped_server_s_leases_are_free_at_once);
async fn a_stopped_server_s_leases_are_free_at_once(engine: Engine) {
    let (store, _dir) = with_robots(engine).await;
    for robot in ["r1", "r2"] {
        store.acquire_lease(robot, "A", S, 100 * S).await.unwrap();
    }
    store.stop_server("A", 2 * S).await.unwrap();
    for robot in ["r1", "r2"] {
        let got = store
            .acquire_lease(robot, "B", 3 * S, 100 * S)
            .await
            .unwrap();
        assert_eq!(
            got,
            Acquired::Taken {
                epoch: 2,
                from: Some("A".into())
            },
            "{robot}"
        );
    }
    let servers = store.servers().await.unwrap();
    assert_eq!(servers[0].stopped_ns, Some(2 * S));
    assert_eq!(servers[1].stopped_ns, None);
    assert_eq!(store.prune_servers(3 * S).await.unwrap(), 1);
    assert_eq!(store.servers().await.unwrap().len(), 1);
}

on_both!(a_fenced_server_cannot_overwrite_the_state_of_a_robot_it_lost);
async fn a_fenced_server_cannot_overwrite_the_state_of_a_robot_it_lost(engine: Engine) {
    let (store, _dir) = with_robots(engine).await;
    let pose = |x: f64, stamp_ns: i64| StoredPose {
        robot_id: "r1".into(),
        map_id: "lab".into(),
        x,
        y: 0.0,
        theta: 0.0,
        covariance: [0.0; 9],
        stamp_ns,
        status: "tracking".into(),
        last_fix_ns: None,
        link: None,
        camera_tilt: None,
    };
    let a = store.clone().fence_owner("A");
    let b = store.clone().fence_owner("B");
    let now = now_ns();
    store
        .acquire_lease("r1", "A", now, now + 60 * S)
        .await
        .unwrap();
    a.write_pose_batch(&[pose(1.0, 1)], &[pose(1.0, 1)])
        .await
        .unwrap();
    a.write_pose_batch(&[pose(2.0, 2)], &[pose(2.0, 2)])
        .await
        .unwrap();
    assert_eq!(store.last_pose("r1").await.unwrap().unwrap().x, 2.0);
    // A's lease lapses (A stopped renewing it) and B takes it over.
    store.release_lease("r1", "A").await.unwrap();
    store
        .acquire_lease("r1", "B", now, now + 60 * S)
        .await
        .unwrap();
    b.write_pose_batch(&[pose(3.0, 3)], &[pose(3.0, 3)])
        .await
        .unwrap();
    // A's late batch (older state) is refused by the fence, history rows and all; B's stands.
    a.write_pose_batch(&[pose(2.5, 4)], &[pose(2.5, 4)])
        .await
        .unwrap();
    assert_eq!(store.last_pose("r1").await.unwrap().unwrap().x, 3.0);
    let history = store.trajectory("r1", 0, i64::MAX, 100).await.unwrap();
    let xs: Vec<f64> = history.iter().map(|p| p.x).collect();
    assert_eq!(
        xs,
        [1.0, 2.0, 3.0],
        "the stale server's history row is fenced off"
    );
    assert_eq!(store.last_pose("r2").await.unwrap(), None);
    // B, the last holder, keeps the robot's state after releasing the lease; A writes again only
    // once it takes the lease itself.
    store.release_lease("r1", "B").await.unwrap();
    let refused = a.write_pose_batch(&[], &[pose(4.0, 5)]).await.unwrap();
    assert!(refused.is_empty(), "a fenced write is not reported written");
    assert_eq!(store.last_pose("r1").await.unwrap().unwrap().x, 3.0);
    store
        .acquire_lease("r1", "A", now, now + 60 * S)
        .await
        .unwrap();
    let written = a
        .write_pose_batch(&[pose(4.0, 5)], &[pose(4.0, 5)])
        .await
        .unwrap();
    assert!(written.contains("r1"));
    assert_eq!(store.last_pose("r1").await.unwrap().unwrap().x, 4.0);
    let history = store.trajectory("r1", 0, i64::MAX, 100).await.unwrap();
    assert_eq!(history.last().map(|p| p.x), Some(4.0));
    assert_eq!(history.len(), 4);
}

on_both!(liveness_locks_show_whether_their_holder_lives);
async fn liveness_locks_show_whether_their_holder_lives(engine: Engine) {
    let (store, _dir) = with_robots(engine).await;
    let held = store.hold_liveness_lock(7).await.unwrap();
    match engine {
        Engine::Sqlite => {
            assert!(held.is_none());
            assert_eq!(store.liveness_lock_held(7).await.unwrap(), None);
        }
        Engine::Postgres => {
            let conn = held.expect("a connection holding the lock");
            assert_eq!(store.liveness_lock_held(7).await.unwrap(), Some(true));
            assert_eq!(store.liveness_lock_held(8).await.unwrap(), Some(false));
            conn.close().await.unwrap();
            // The database frees the lock as soon as the closed connection's backend exits.
            let mut held = Some(true);
            for _ in 0..100 {
                held = store.liveness_lock_held(7).await.unwrap();
                if held == Some(false) {
                    break;
                }
                tokio::time::sleep(std::time::Duration::from_millis(20)).await;
            }
            assert_eq!(held, Some(false));
        }
    }
}

on_both!(a_survey_being_solved_collects_the_servers_that_stored_their_frames);
async fn a_survey_being_solved_collects_the_servers_that_stored_their_frames(engine: Engine) {
    let (store, _dir) = with_robots(engine).await;
    let survey = SurveyRecord {
        id: "s-1".into(),
        map_id: "lab".into(),
        status: "recording".into(),
        reference_ids: Vec::new(),
        ceiling_height_m: None,
        created_ns: 1,
        updated_ns: 1,
        result: None,
        error: None,
    };
    store.insert_survey(&survey).await.unwrap();
    assert!(store.solving_surveys().await.unwrap().is_empty());
    assert!(
        store.stop_recording("s-1").await.unwrap(),
        "it was recording"
    );
    assert!(!store.stop_recording("s-1").await.unwrap(), "once");
    assert_eq!(store.solving_surveys().await.unwrap(), ["s-1"]);
    assert!(store.recording_surveys().await.unwrap().is_empty());
    store.note_survey_flushed("s-1", "B").await.unwrap();
    store.note_survey_flushed("s-1", "B").await.unwrap();
    store.note_survey_flushed("s-1", "A").await.unwrap();
    assert_eq!(store.survey_flushes("s-1").await.unwrap(), ["A", "B"]);
    // A survey deleted meanwhile needs no note, and its notes go with it.
    store.note_survey_flushed("gone", "A").await.unwrap();
    store.delete_survey("lab", "s-1").await.unwrap();
    assert!(store.survey_flushes("s-1").await.unwrap().is_empty());
    assert!(store.solving_surveys().await.unwrap().is_empty());
}

on_both!(leases_are_stamped_by_the_database_clock);
async fn leases_are_stamped_by_the_database_clock(engine: Engine) {
    let (store, _dir) = store_with_robot(engine).await;
    let before = now_ns();
    let first = store.clock_ns().await.unwrap();
    let second = store.clock_ns().await.unwrap();
    // The database runs on this machine here, so its clock reads this one's within a second.
    assert!((first - before).abs() < S, "{first} against {before}");
    assert!(second >= first);
}
