//! The live pose stream over real HTTP: a subscriber sees every pose of a robot in order, with
//! its connection events, and a reconnection with `Last-Event-ID` replays what it missed.

use std::time::Duration;

use serde_json::Value;

use crate::harness::{ADMIN_KEY, TestApp, spawn_app, synth_robot};

/// One SSE event: name, id and JSON data.
#[derive(Debug)]
pub(crate) struct Sse {
    pub(crate) event: String,
    pub(crate) id: Option<u64>,
    pub(crate) data: Value,
}

/// An open event stream and what it has not parsed yet.
pub(crate) struct Subscriber {
    response: reqwest::Response,
    pending: String,
}

impl Subscriber {
    pub(crate) async fn open(app: &TestApp, query: &str, last_event_id: Option<u64>) -> Self {
        let mut req = reqwest::Client::new()
            .get(format!("{}/v1/poses/stream?{query}", app.base))
            .bearer_auth(ADMIN_KEY);
        if let Some(id) = last_event_id {
            req = req.header("Last-Event-ID", id.to_string());
        }
        let response = req.send().await.unwrap();
        assert_eq!(response.status(), 200);
        let ct = response.headers()["content-type"]
            .to_str()
            .unwrap()
            .to_owned();
        assert!(ct.starts_with("text/event-stream"), "{ct}");
        Self {
            response,
            pending: String::new(),
        }
    }

    /// The next event (keep-alive comments skipped), within 10 s.
    pub(crate) async fn next(&mut self) -> Sse {
        loop {
            if let Some(end) = self.pending.find("\n\n") {
                let block: String = self.pending.drain(..end + 2).collect();
                let (mut event, mut id, mut data) = (String::new(), None, String::new());
                for line in block.lines() {
                    if let Some(v) = line.strip_prefix("event:") {
                        event = v.trim().to_owned();
                    } else if let Some(v) = line.strip_prefix("id:") {
                        id = v.trim().parse().ok();
                    } else if let Some(v) = line.strip_prefix("data:") {
                        data.push_str(v.trim());
                    }
                }
                if !data.is_empty() {
                    return Sse {
                        event,
                        id,
                        data: serde_json::from_str(&data).unwrap(),
                    };
                }
                continue;
            }
            let chunk = tokio::time::timeout(Duration::from_secs(10), self.response.chunk())
                .await
                .expect("an event within 10 s")
                .unwrap()
                .expect("the stream stays open");
            self.pending.push_str(&String::from_utf8_lossy(&chunk));
        }
    }

    /// The next `n` pose events, skipping the others.
    async fn poses(&mut self, n: usize) -> Vec<Sse> {
        let mut out = Vec::new();
        while out.len() < n {
            let e = self.next().await;
            if e.event == "pose" {
                out.push(e);
            }
        }
        out
    }
}

#[tokio::test]
async fn every_pose_in_order_and_last_event_id_replays_the_rest() {
    let app = spawn_app().await;
    let map = app.create_demo_map("hall").await;
    let token = app.register("rb-1", "hall").await;
    let _other = app.register("rb-2", "hall").await;
    let mut sub = Subscriber::open(&app, "robot=rb-1", None).await;
    let mut robot = synth_robot(&map, 8);
    let mut link = app.link("rb-1", &token, &robot).await;
    for _ in 0..20 {
        link.observe(robot.next_observation()).await.unwrap();
        link.answers().await.unwrap();
    }
    let first = sub.next().await;
    assert_eq!(first.event, "connection");
    assert_eq!(first.data["connection"]["state"], "online");
    let poses = sub.poses(20).await;
    let seqs: Vec<u64> = poses
        .iter()
        .map(|e| e.data["seq"].as_u64().unwrap())
        .collect();
    assert_eq!(seqs, (1..=20).collect::<Vec<_>>(), "every pose, in order");
    assert!(poses.iter().all(|e| e.data["robot_id"] == "rb-1"));
    let ids: Vec<u64> = poses.iter().map(|e| e.id.unwrap()).collect();
    assert!(ids.windows(2).all(|w| w[0] < w[1]), "{ids:?}");

    // A subscriber that saw up to the 10th pose resumes after it.
    let mut resumed = Subscriber::open(&app, "robot=rb-1", Some(ids[9])).await;
    let rest = resumed.poses(10).await;
    let seqs: Vec<u64> = rest
        .iter()
        .map(|e| e.data["seq"].as_u64().unwrap())
        .collect();
    assert_eq!(seqs, (11..=20).collect::<Vec<_>>());

    // Unknown parameters and bad values are refused by name.
    let (status, body) = app.get("/v1/poses/stream?max_hz=0").await;
    assert_eq!(status, 422, "{body}");
    assert_eq!(body["error"]["field"], "max_hz");
    drop(link);
    drop(sub);
    drop(resumed);
    app.stop().await;
}

#[tokio::test]
async fn a_browser_opens_the_stream_with_a_short_lived_token() {
    let app = spawn_app().await;
    let (status, viewer) = app
        .post(
            "/v1/keys",
            &serde_json::json!({"id": "page", "role": "viewer"}),
        )
        .await;
    assert!(status.is_success(), "{viewer}");
    let viewer_key = viewer["key"].as_str().unwrap().to_owned();
    let minted = reqwest::Client::new()
        .post(format!("{}/v1/stream-tokens", app.base))
        .bearer_auth(&viewer_key)
        .send()
        .await
        .unwrap();
    assert_eq!(minted.status(), 201, "a viewer key may mint");
    let body: Value = minted.json().await.unwrap();
    assert_eq!(body["expires_in_s"], 60);
    let token = body["token"].as_str().unwrap();
    let client = reqwest::Client::new();
    let stream = |query: String| {
        client
            .get(format!("{}/v1/poses/stream?{query}", app.base))
            .send()
    };
    let open = stream(format!("token={token}")).await.unwrap();
    assert_eq!(open.status(), 200);
    assert!(
        open.headers()["content-type"]
            .to_str()
            .unwrap()
            .starts_with("text/event-stream")
    );
    drop(open);
    for query in [
        "token=st_forged".to_string(),
        String::new(),
        "bogus=1".to_string(),
    ] {
        let r = stream(query.clone()).await.unwrap();
        assert_eq!(r.status(), 401, "{query}");
    }
    let r = client
        .post(format!("{}/v1/stream-tokens", app.base))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 401, "minting needs a key");
    app.stop().await;
}

#[tokio::test]
async fn the_websocket_carries_the_same_events_and_resumes_after_an_id() {
    use tokio_stream::StreamExt;
    use tokio_tungstenite::tungstenite::Message;
    let app = spawn_app().await;
    let map = app.create_demo_map("hall").await;
    let token = app.register("rb-1", "hall").await;
    let minted = reqwest::Client::new()
        .post(format!("{}/v1/stream-tokens", app.base))
        .bearer_auth(ADMIN_KEY)
        .send()
        .await
        .unwrap();
    let st: Value = minted.json().await.unwrap();
    let url = format!(
        "ws://{}/v1/poses/ws?robot=rb-1&token={}",
        app.http,
        st["token"].as_str().unwrap()
    );
    let (mut ws, _) = tokio_tungstenite::connect_async(url.as_str())
        .await
        .unwrap();
    let mut robot = synth_robot(&map, 9);
    let mut link = app.link("rb-1", &token, &robot).await;
    for _ in 0..5 {
        link.observe(robot.next_observation()).await.unwrap();
        link.answers().await.unwrap();
    }
    let mut events: Vec<Value> = Vec::new();
    while events.iter().filter(|e| e["event"] == "pose").count() < 5 {
        let msg = tokio::time::timeout(Duration::from_secs(10), ws.next())
            .await
            .expect("a message within 10 s")
            .unwrap()
            .unwrap();
        if let Message::Text(t) = msg {
            events.push(serde_json::from_str(t.as_str()).unwrap());
        }
    }
    assert_eq!(events[0]["event"], "connection");
    let poses: Vec<&Value> = events.iter().filter(|e| e["event"] == "pose").collect();
    let seqs: Vec<u64> = poses
        .iter()
        .map(|e| e["data"]["seq"].as_u64().unwrap_or_else(|| panic!("{e}")))
        .collect();
    assert_eq!(seqs, [1, 2, 3, 4, 5]);
    // Resuming after the second pose replays the third to the fifth.
    let after = poses[1]["id"].as_u64().unwrap();
    let resume = format!("{url}&last_event_id={after}");
    let (mut again, _) = tokio_tungstenite::connect_async(resume.as_str())
        .await
        .unwrap();
    let mut replayed = Vec::new();
    while replayed.len() < 3 {
        let msg = tokio::time::timeout(Duration::from_secs(10), again.next())
            .await
            .unwrap()
            .unwrap()
            .unwrap();
        if let Message::Text(t) = msg {
            let e: Value = serde_json::from_str(t.as_str()).unwrap();
            if e["event"] == "pose" {
                replayed.push(e["data"]["seq"].as_u64().unwrap());
            }
        }
    }
    assert_eq!(replayed, [3, 4, 5]);
    // No key and no token: refused before the upgrade.
    let refused = tokio_tungstenite::connect_async(format!("ws://{}/v1/poses/ws", app.http)).await;
    assert!(refused.is_err());
    drop((ws, again, link));
    app.stop().await;
}
