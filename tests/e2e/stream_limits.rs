//! Limits on the live streams that hold against one client: one key flooding
//! `POST /v1/stream-tokens` runs out of its own share (`limits.max_stream_tokens_per_key`) while
//! every other key still mints; deleting a key ends the streams it opened (by header or through a
//! stream token, SSE and WebSocket) within a second and its tokens are refused at once, on this
//! server and on another server sharing the database.

use std::time::{Duration, Instant};

use reqwest::{Method, StatusCode};
use serde_json::{Value, json};

use crate::harness::{ADMIN_KEY, TestApp, spawn_app, spawn_app_at};

/// How soon a deleted key's streams must end on the server that deleted it.
const ENDS_WITHIN: Duration = Duration::from_secs(1);

/// Creates the key `id` with `role` on `app`; returns the key.
pub(crate) async fn new_key(app: &TestApp, id: &str, role: &str) -> String {
    let (status, body) = app
        .post("/v1/keys", &json!({ "id": id, "role": role }))
        .await;
    assert_eq!(status, StatusCode::CREATED, "{body}");
    body["key"].as_str().unwrap().to_owned()
}

/// `POST /v1/stream-tokens` with `key`.
async fn mint(app: &TestApp, key: &str) -> (StatusCode, Value) {
    app.call(Method::POST, "/v1/stream-tokens", Some(key), None)
        .await
}

/// Opens `GET /v1/poses/stream?{query}`, with `key` in the header when given.
async fn open_sse(app: &TestApp, query: &str, key: Option<&str>) -> reqwest::Response {
    let mut req = app
        .client
        .get(format!("{}/v1/poses/stream?{query}", app.base));
    if let Some(k) = key {
        req = req.bearer_auth(k);
    }
    req.send().await.unwrap()
}

/// Reads an open SSE answer until the server ends it (within 10 s); everything it sent.
async fn until_ended(mut response: reqwest::Response) -> String {
    let mut text = String::new();
    let read = async {
        while let Some(chunk) = response.chunk().await.unwrap() {
            text.push_str(&String::from_utf8_lossy(&chunk));
        }
    };
    tokio::time::timeout(Duration::from_secs(10), read)
        .await
        .expect("the stream ends within 10 s");
    text
}

#[tokio::test]
async fn one_key_flooding_stream_tokens_leaves_the_other_keys_minting() {
    let app = spawn_app().await;
    let flood = new_key(&app, "flood", "viewer").await;
    let wall = new_key(&app, "wall", "viewer").await;
    let start = Instant::now();
    let mut minted = Vec::new();
    let refusal = loop {
        let (status, body) = mint(&app, &flood).await;
        if status != StatusCode::CREATED {
            break (status, body);
        }
        minted.push(body["token"].as_str().unwrap().to_owned());
        assert!(minted.len() <= 100, "one key minted past its default share");
    };
    eprintln!(
        "stream tokens: one key refused after {} tokens in {} ms",
        minted.len(),
        start.elapsed().as_millis()
    );
    assert_eq!(minted.len(), 100, "the default share is 100 tokens a key");
    let (status, body) = refusal;
    assert_eq!(status, StatusCode::CONFLICT, "{body}");
    let message = body["error"]["message"].as_str().unwrap();
    assert!(
        message.contains("limits.max_stream_tokens_per_key"),
        "{body}"
    );
    for key in [wall.as_str(), ADMIN_KEY] {
        let (status, body) = mint(&app, key).await;
        assert_eq!(
            status,
            StatusCode::CREATED,
            "another key still mints: {body}"
        );
    }
    // The flooding key's own tokens still open streams.
    let open = open_sse(&app, &format!("token={}", minted[0]), None).await;
    assert_eq!(open.status(), StatusCode::OK);
    drop(open);
    app.stop().await;
}

#[tokio::test]
async fn a_smaller_per_key_share_is_configurable_and_the_server_ceiling_holds() {
    let app = crate::harness::spawn_app_with_config(|c| {
        c.limits.max_stream_tokens_per_key = 3;
        c.limits.max_stream_tokens = 5;
    })
    .await;
    let (a, b) = (
        new_key(&app, "a", "viewer").await,
        new_key(&app, "b", "viewer").await,
    );
    let mut statuses = Vec::new();
    for _ in 0..4 {
        statuses.push(mint(&app, &a).await.0.as_u16());
    }
    assert_eq!(statuses, [201, 201, 201, 409]);
    assert_eq!(mint(&app, &b).await.0, StatusCode::CREATED);
    assert_eq!(mint(&app, &b).await.0, StatusCode::CREATED);
    let (status, body) = mint(&app, ADMIN_KEY).await;
    assert_eq!(status, StatusCode::CONFLICT, "{body}");
    assert!(
        body["error"]["message"]
            .as_str()
            .unwrap()
            .contains("limits.max_stream_tokens`"),
        "{body}"
    );
    app.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn deleting_a_key_ends_its_streams_and_refuses_its_tokens_at_once() {
    use tokio_stream::StreamExt;
    use tokio_tungstenite::tungstenite::Message;
    let app = spawn_app().await;
    let key = new_key(&app, "page", "viewer").await;
    let token = mint(&app, &key).await.1["token"]
        .as_str()
        .unwrap()
        .to_owned();
    let by_header = open_sse(&app, "", Some(&key)).await;
    let by_token = open_sse(&app, &format!("token={token}"), None).await;
    let mut admin = open_sse(&app, "", Some(ADMIN_KEY)).await;
    for r in [&by_header, &by_token, &admin] {
        assert_eq!(r.status(), StatusCode::OK);
    }
    let ws_url = format!("ws://{}/v1/poses/ws?token={token}", app.http);
    let (mut ws, _) = tokio_tungstenite::connect_async(ws_url.as_str())
        .await
        .unwrap();

    let deleted = Instant::now();
    let (status, _) = app.delete("/v1/keys/page").await;
    assert_eq!(status, StatusCode::NO_CONTENT);
    let (header_text, token_text) = tokio::join!(until_ended(by_header), until_ended(by_token));
    let sse_took = deleted.elapsed();
    let mut ws_text = String::new();
    while let Some(msg) = tokio::time::timeout(Duration::from_secs(10), ws.next())
        .await
        .expect("the WebSocket ends within 10 s")
    {
        match msg {
            Ok(Message::Text(t)) => ws_text.push_str(t.as_str()),
            Ok(Message::Close(_)) | Err(_) => break,
            Ok(_) => {}
        }
    }
    let ws_took = deleted.elapsed();
    eprintln!(
        "deleted key: SSE streams ended after {} ms, the WebSocket after {} ms",
        sse_took.as_millis(),
        ws_took.as_millis()
    );
    for (what, text) in [
        ("header", &header_text),
        ("token", &token_text),
        ("ws", &ws_text),
    ] {
        assert!(text.contains("key_deleted"), "{what}: {text}");
    }
    assert!(sse_took < ENDS_WITHIN && ws_took < ENDS_WITHIN);

    // The token is refused at once, and the admin's own stream runs on.
    let again = open_sse(&app, &format!("token={token}"), None).await;
    assert_eq!(again.status(), StatusCode::UNAUTHORIZED);
    assert_eq!(mint(&app, &key).await.0, StatusCode::UNAUTHORIZED);
    let still = tokio::time::timeout(Duration::from_millis(300), admin.chunk()).await;
    assert!(still.is_err(), "the admin stream stays open: {still:?}");
    drop(admin);
    app.stop().await;
}

/// Two servers on one PostgreSQL database (the default `cluster.sync_interval_ms` of 500 ms): a
/// key deleted through the first ends its streams on the second and its token there is refused.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_key_deleted_on_another_server_ends_its_streams_here() {
    let db = asterism_server::store::scratch::fresh_database().await;
    let first = spawn_app_at(std::path::Path::new(&db)).await;
    let second = spawn_app_at(std::path::Path::new(&db)).await;
    let key = new_key(&first, "wall", "viewer").await;
    let start = Instant::now();
    let token = loop {
        let (status, body) = mint(&second, &key).await;
        if status == StatusCode::CREATED {
            break body["token"].as_str().unwrap().to_owned();
        }
        assert!(start.elapsed() < Duration::from_secs(10), "{body}");
        tokio::time::sleep(Duration::from_millis(20)).await;
    };
    let by_header = open_sse(&second, "", Some(&key)).await;
    let by_token = open_sse(&second, &format!("token={token}"), None).await;
    assert_eq!(by_header.status(), StatusCode::OK);
    assert_eq!(by_token.status(), StatusCode::OK);
    let deleted = Instant::now();
    assert_eq!(
        first.delete("/v1/keys/wall").await.0,
        StatusCode::NO_CONTENT
    );
    let (header_text, token_text) = tokio::join!(until_ended(by_header), until_ended(by_token));
    let took = deleted.elapsed();
    eprintln!(
        "deleted key: the other server's streams ended after {} ms",
        took.as_millis()
    );
    assert!(header_text.contains("key_deleted") && token_text.contains("key_deleted"));
    // One sync pass (500 ms) and the request's own time.
    assert!(
        took < Duration::from_millis(1500),
        "{} ms",
        took.as_millis()
    );
    let again = open_sse(&second, &format!("token={token}"), None).await;
    assert_eq!(again.status(), StatusCode::UNAUTHORIZED);
    second.stop().await;
    first.stop().await;
}
