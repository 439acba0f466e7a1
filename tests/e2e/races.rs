//! Concurrent writers against a real server: what black-box testing found, reproduced. Every
//! answer must be one the API documents (never a 500), and the state left behind must be
//! consistent between the database and the running fleet.

use std::collections::BTreeMap;
use std::sync::Arc;
use std::time::{Duration, Instant};

use reqwest::StatusCode;
use serde_json::json;

use crate::harness::{TestApp, spawn_app};

/// Runs `tasks` copies of `job(app, task index)` in a loop until `for_s` seconds have passed and
/// counts the statuses they got.
async fn hammer<F, Fut>(app: &Arc<TestApp>, tasks: usize, for_s: f64, job: F) -> BTreeMap<u16, u64>
where
    F: Fn(Arc<TestApp>, usize) -> Fut + Send + Sync + Clone + 'static,
    Fut: std::future::Future<Output = Vec<StatusCode>> + Send,
{
    let mut set = tokio::task::JoinSet::new();
    let until = Instant::now() + Duration::from_secs_f64(for_s);
    for i in 0..tasks {
        let (app, job) = (app.clone(), job.clone());
        set.spawn(async move {
            let mut seen = Vec::new();
            while Instant::now() < until {
                seen.extend(job(app.clone(), i).await);
            }
            seen
        });
    }
    let mut counts = BTreeMap::new();
    while let Some(r) = set.join_next().await {
        for s in r.expect("task ran") {
            *counts.entry(s.as_u16()).or_insert(0) += 1;
        }
    }
    counts
}

/// Registering and deleting one robot id from ten writers at once leaves the robot either fully
/// registered (the fleet and the database agree) or fully gone — never one in the database that
/// the API cannot see (`GET` 404, `POST` 409, `DELETE` 404).
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn registering_and_deleting_one_robot_at_once_leaves_no_ghost() {
    let app = Arc::new(spawn_app().await);
    app.create_demo_map("hall").await;
    let robot = json!({ "id": "r", "name": "R", "map_id": "hall" });
    let mut seen = BTreeMap::new();
    for round in 0..3 {
        let body = robot.clone();
        let writers = hammer(&app, 5, 1.0, move |app, _| {
            let body = body.clone();
            async move { vec![app.post("/v1/robots", &body).await.0] }
        });
        let deleters = hammer(&app, 5, 1.0, |app, _| async move {
            vec![app.delete("/v1/robots/r").await.0]
        });
        let (w, d) = tokio::join!(writers, deleters);
        for (s, n) in w.into_iter().chain(d) {
            *seen.entry(s).or_insert(0) += n;
        }
        let (get, _) = app.get("/v1/robots/r").await;
        let (again, _) = app.post("/v1/robots", &robot).await;
        match get {
            StatusCode::OK => assert_eq!(again, StatusCode::CONFLICT, "round {round}"),
            StatusCode::NOT_FOUND => {
                assert_eq!(again, StatusCode::CREATED, "round {round}: a ghost")
            }
            other => panic!("round {round}: GET answered {other}"),
        }
        let (del, _) = app.delete("/v1/robots/r").await;
        assert_eq!(
            del,
            StatusCode::NO_CONTENT,
            "round {round}: the robot can be deleted"
        );
    }
    let allowed = [201, 204, 404, 409];
    assert!(seen.keys().all(|s| allowed.contains(s)), "{seen:?}");
    assert!(
        seen.get(&201).is_some_and(|&n| n > 1) && seen.get(&204).is_some_and(|&n| n > 1),
        "{seen:?}"
    );
    Arc::try_unwrap(app).ok().expect("tasks done").stop().await;
}

/// Maps created and deleted by five writers while ten others create and delete API keys: every
/// deletion answers 204 or a documented refusal, none `database is locked`.
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn map_deletions_under_concurrent_writes_never_fail() {
    let app = Arc::new(spawn_app().await);
    let maps = hammer(&app, 5, 3.0, |app, i| async move {
        let id = format!("m{i}");
        let doc = json!({ "id": id, "name": "M", "palette": ["red", "green"], "landmarks": [] });
        let created = app.post("/v1/maps", &doc).await.0;
        let deleted = app.delete(&format!("/v1/maps/{id}")).await.0;
        vec![created, deleted]
    });
    let keys = hammer(&app, 10, 3.0, |app, i| async move {
        let id = format!("k{i}");
        let created = app
            .post("/v1/keys", &json!({ "id": id, "role": "viewer" }))
            .await
            .0;
        let deleted = app.delete(&format!("/v1/keys/{id}")).await.0;
        vec![created, deleted]
    });
    let (maps, keys) = tokio::join!(maps, keys);
    assert!(
        maps.keys().all(|s| [201, 204].contains(s)),
        "maps: {maps:?}"
    );
    assert!(
        keys.keys().all(|s| [201, 204].contains(s)),
        "keys: {keys:?}"
    );
    assert!(maps.get(&204).is_some_and(|&n| n > 10), "{maps:?}");
    Arc::try_unwrap(app).ok().expect("tasks done").stop().await;
}

/// Reads from `conn` until the server closes it (`true`) or `within_s` passes (`false`).
async fn closed_within(conn: &mut tokio::net::TcpStream, within_s: f64) -> bool {
    use tokio::io::AsyncReadExt;
    let mut buf = [0u8; 512];
    let deadline = tokio::time::Instant::now() + Duration::from_secs_f64(within_s);
    loop {
        match tokio::time::timeout_at(deadline, conn.read(&mut buf)).await {
            Err(_) => return false,
            Ok(Ok(0) | Err(_)) => return true,
            Ok(Ok(_)) => {} // the server's HTTP/2 settings or an error page: keep reading
        }
    }
}

/// Idle connections are closed on both ports — a raw TCP connection, a bare HTTP/2 preface,
/// unfinished headers — and at the connection cap newcomers wait for a slot instead of being
/// lost: with three idle connections holding a cap of three, a REST request still succeeds.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn idle_connections_are_closed_and_the_cap_makes_newcomers_wait() {
    use tokio::io::AsyncWriteExt;
    use tokio::net::TcpStream;
    let app = crate::harness::spawn_app_with_config(|c| {
        c.limits.idle_timeout_s = 1;
        c.limits.max_connections = 3;
    })
    .await;
    let mut raw = TcpStream::connect(app.http).await.unwrap();
    assert!(
        closed_within(&mut raw, 5.0).await,
        "a silent TCP connection is closed"
    );
    let mut preface = TcpStream::connect(app.grpc).await.unwrap();
    preface
        .write_all(b"PRI * HTTP/2.0\r\n\r\nSM\r\n\r\n")
        .await
        .unwrap();
    assert!(
        closed_within(&mut preface, 5.0).await,
        "a bare HTTP/2 preface is closed"
    );
    let mut partial = TcpStream::connect(app.http).await.unwrap();
    partial
        .write_all(b"GET /healthz HTTP/1.1\r\nHost: x\r\n")
        .await
        .unwrap();
    assert!(
        closed_within(&mut partial, 5.0).await,
        "unfinished headers are closed"
    );

    let mut held = Vec::new();
    for _ in 0..3 {
        held.push(TcpStream::connect(app.http).await.unwrap());
    }
    let (status, _) = app.get("/healthz").await;
    assert_eq!(
        status,
        StatusCode::OK,
        "the request waited for a slot and was answered"
    );
    for mut c in held {
        assert!(closed_within(&mut c, 5.0).await);
    }
    app.stop().await;
}

/// A client that trickles a request's headers a byte every 200 ms never lets the connection
/// idle, yet it is closed at the header read deadline (1 s here), and the server still answers
/// others meanwhile.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn trickled_headers_are_closed_at_the_header_deadline() {
    use tokio::io::AsyncWriteExt;
    use tokio::net::TcpStream;
    let app = crate::harness::spawn_app_with_config(|c| {
        c.limits.idle_timeout_s = 60;
        c.limits.header_read_timeout_s = 1;
    })
    .await;
    let mut slow = TcpStream::connect(app.http).await.unwrap();
    slow.write_all(b"GET /healthz HTTP/1.1\r\n").await.unwrap();
    let started = std::time::Instant::now();
    let mut closed = false;
    for byte in b"X-Slow: ".iter().cycle().take(40) {
        if slow.write_all(&[*byte]).await.is_err() || closed_within(&mut slow, 0.2).await {
            closed = true;
            break;
        }
    }
    let took = started.elapsed().as_secs_f64();
    assert!(closed, "still open after {took:.1} s of trickled headers");
    assert!(took < 4.0, "closed only after {took:.1} s");
    let (status, _) = app.get("/healthz").await;
    assert_eq!(status, StatusCode::OK);
    app.stop().await;
}
