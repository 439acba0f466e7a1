//! The fleet benchmark's load generator, built not to be the bottleneck: every robot's
//! observations are made and encoded before the run (gRPC frames of bytes), each robot's stream
//! is a bare HTTP/2 stream (the `h2` crate, without the gRPC client's buffering and codec
//! layers), and a few tasks drive many robots each — a task sends its robots' frames on their
//! schedules and reads all of their answers, which it decodes only to find the poses. The robots
//! stream open loop, as cameras do: an observation goes out on its frame's time whether or not
//! the last one was answered.

use std::net::{IpAddr, Ipv4Addr, SocketAddr};
use std::pin::Pin;
use std::task::{Context, Poll};
use std::time::Duration;

use anyhow::Context as _;
use asterism_proto::v1 as pb;
use bytes::{Buf, Bytes, BytesMut};
use futures_util::stream::{SelectAll, Stream, StreamExt};
use prost::Message;
use tokio::time::Instant;

/// A robot's connections from one source address at most: below the server's default share of
/// connections per address (`limits.max_connections_per_address`, 256).
const ROBOTS_PER_SOURCE: usize = 200;
/// The HTTP/2 receive windows of the generator's connections, bytes.
const WINDOW: u32 = 256 << 10;
/// How long answers may still arrive after the last observation was sent.
const DRAIN: Duration = Duration::from_secs(3);

/// One robot's open stream, with its whole run of observations encoded.
pub(crate) struct LoadRobot {
    send: h2::SendStream<Bytes>,
    /// Its answers, until its driver takes them.
    answers: Option<Answers>,
    /// The observations' gRPC frames, in order.
    frames: Vec<Bytes>,
    /// The sequence number of `frames[0]`.
    first_seq: u64,
    /// When each frame was sent.
    sent: Vec<Option<Instant>>,
    /// Answer bytes not yet making a whole frame.
    pending: BytesMut,
    /// Frame phase within the period.
    phase: Duration,
}

/// The source address of robot `i`'s connection to `server`: on loopback, robots are spread over
/// 127.0.0.x (any of which reaches a loopback server) as a fleet comes from many hosts.
pub(crate) fn source_for(server: SocketAddr, i: usize) -> Option<IpAddr> {
    let IpAddr::V4(v4) = server.ip() else {
        return None;
    };
    if !v4.is_loopback() {
        return None;
    }
    let host = 1 + (i / ROBOTS_PER_SOURCE) % 250;
    Some(IpAddr::V4(Ipv4Addr::new(127, 0, 0, host as u8)))
}

/// One message as a gRPC frame: no compression flag, length, bytes.
pub(crate) fn grpc_frame(msg: &pb::EdgeMessage) -> Bytes {
    let body = msg.encode_to_vec();
    let mut frame = BytesMut::with_capacity(5 + body.len());
    frame.extend_from_slice(&[0]);
    frame.extend_from_slice(&u32::try_from(body.len()).unwrap_or(u32::MAX).to_be_bytes());
    frame.extend_from_slice(&body);
    frame.freeze()
}

/// The next whole gRPC frame's message out of `buf`, if one is there.
fn take_frame(buf: &mut BytesMut) -> Option<Bytes> {
    if buf.len() < 5 {
        return None;
    }
    let len = u32::from_be_bytes([buf[1], buf[2], buf[3], buf[4]]) as usize;
    if buf.len() < 5 + len {
        return None;
    }
    buf.advance(5);
    Some(buf.split_to(len).freeze())
}

/// Opens robot `id`'s stream to `server` from `source` with `token`, sends `hello` and reads the
/// session's first acknowledgement; `observations` are the run's, sent later by a driver.
pub(crate) async fn open(
    server: SocketAddr,
    source: Option<IpAddr>,
    token: &str,
    hello: pb::Hello,
    observations: Vec<pb::Observation>,
) -> anyhow::Result<LoadRobot> {
    let mut client = connect(server, source).await?;
    let request = http::Request::builder()
        .method("POST")
        .uri(format!("http://{server}/asterism.v1.EdgeLink/Link"))
        .header("content-type", "application/grpc")
        .header("te", "trailers")
        .header("authorization", format!("Bearer {token}"))
        .body(())?;
    let (response, mut send) = client.send_request(request, false)?;
    let hello = pb::EdgeMessage {
        body: Some(pb::edge_message::Body::Hello(hello)),
    };
    send.send_data(grpc_frame(&hello), false)?;
    let response = response.await?;
    refused(&response)?;
    let mut answers = Answers(response.into_body());
    let mut pending = BytesMut::new();
    let first = first_answer(&mut answers, &mut pending).await?;
    anyhow::ensure!(
        matches!(first.body, Some(pb::server_message::Body::Ack(_))),
        "expected the session's ack first, got {first:?}"
    );
    let wrap = |o: pb::Observation| pb::EdgeMessage {
        body: Some(pb::edge_message::Body::Observation(o)),
    };
    let first_seq = observations.first().map_or(1, |o| o.seq);
    let frames: Vec<Bytes> = observations
        .into_iter()
        .map(|o| grpc_frame(&wrap(o)))
        .collect();
    Ok(LoadRobot {
        send,
        answers: Some(answers),
        sent: vec![None; frames.len()],
        frames,
        first_seq,
        pending,
        phase: Duration::ZERO,
    })
}

/// An HTTP/2 connection to `server` from `source` (Nagle off, wide receive windows), its I/O
/// driven by a task of its own, ready for a request.
async fn connect(
    server: SocketAddr,
    source: Option<IpAddr>,
) -> anyhow::Result<h2::client::SendRequest<Bytes>> {
    let socket = tokio::net::TcpSocket::new_v4()?;
    if let Some(ip) = source {
        socket.bind(SocketAddr::new(ip, 0))?;
    }
    let tcp = socket.connect(server).await.context("connecting")?;
    tcp.set_nodelay(true)?;
    let (client, connection) = h2::client::Builder::new()
        .initial_window_size(WINDOW)
        .initial_connection_window_size(WINDOW)
        .handshake::<_, Bytes>(tcp)
        .await?;
    tokio::spawn(async move {
        let _ = connection.await;
    });
    Ok(client.ready().await?)
}

/// The call's refusal, when the server answered with a status in the headers alone
/// (`grpc-status N: message`).
fn refused(response: &http::Response<h2::RecvStream>) -> anyhow::Result<()> {
    anyhow::ensure!(response.status() == 200, "HTTP {}", response.status());
    let header = |name: &str| {
        response
            .headers()
            .get(name)
            .and_then(|v| v.to_str().ok())
            .map(str::to_owned)
    };
    if let Some(code) = header("grpc-status") {
        let message = header("grpc-message").unwrap_or_default();
        anyhow::bail!("grpc-status {code}: {message}");
    }
    Ok(())
}

/// The stream's first message; what follows it stays in `pending`.
async fn first_answer(
    answers: &mut Answers,
    pending: &mut BytesMut,
) -> anyhow::Result<pb::ServerMessage> {
    loop {
        if let Some(m) = take_frame(pending) {
            return Ok(pb::ServerMessage::decode(m)?);
        }
        let chunk = answers
            .0
            .data()
            .await
            .context("the stream ended before its ack")??;
        answers.0.flow_control().release_capacity(chunk.len())?;
        pending.extend_from_slice(&chunk);
    }
}

/// A robot's answer bytes as a stream that [`SelectAll`] polls only when woken.
struct Answers(h2::RecvStream);

/// The answer bytes of the driver's robot at an index, or its stream's end (`None`).
struct Chunk(usize, Option<Result<Bytes, h2::Error>>);

/// [`Answers`] tagged with its robot's index in its driver; ends after yielding its end.
struct Tagged(usize, Option<Answers>);

impl Stream for Tagged {
    type Item = Chunk;

    fn poll_next(mut self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<Option<Chunk>> {
        let i = self.0;
        let Some(answers) = self.1.as_mut() else {
            return Poll::Ready(None);
        };
        match answers.0.poll_data(cx) {
            Poll::Pending => Poll::Pending,
            Poll::Ready(Some(Ok(b))) => {
                let _ = answers.0.flow_control().release_capacity(b.len());
                Poll::Ready(Some(Chunk(i, Some(Ok(b)))))
            }
            Poll::Ready(Some(Err(e))) => {
                self.1 = None;
                Poll::Ready(Some(Chunk(i, Some(Err(e)))))
            }
            Poll::Ready(None) => {
                self.1 = None;
                Poll::Ready(Some(Chunk(i, None)))
            }
        }
    }
}

/// What one driver measured.
#[derive(Debug, Default)]
pub(crate) struct Driven {
    /// Observation-to-pose latencies, ms.
    pub latencies: Vec<f64>,
    /// Observations answered with an error, or not answered by the end of the drain.
    pub failed: u64,
    /// Poses that came with a landmark fix.
    pub fixed: u64,
}

/// Splits `robots` over `drivers` tasks, each robot `i` at phase `phases[i]` within `period`,
/// starting at `start`; returns what each measured.
pub(crate) fn drive_all(
    robots: Vec<LoadRobot>,
    phases: &[Duration],
    drivers: usize,
    start: Instant,
    period: Duration,
) -> Vec<tokio::task::JoinHandle<Driven>> {
    let drivers = drivers.clamp(1, robots.len().max(1));
    let mut shards: Vec<Vec<LoadRobot>> = (0..drivers).map(|_| Vec::new()).collect();
    for (i, mut r) in robots.into_iter().enumerate() {
        r.phase = phases[i];
        shards[i % drivers].push(r);
    }
    shards
        .into_iter()
        .map(|shard| tokio::spawn(drive(shard, start, period)))
        .collect()
}

/// One driver: sends its robots' frames on their schedules (robot by robot in phase order,
/// round by round) and reads their answers meanwhile, then drains the answers.
async fn drive(mut robots: Vec<LoadRobot>, start: Instant, period: Duration) -> Driven {
    robots.sort_by_key(|r| r.phase);
    let mut answers = SelectAll::new();
    for (i, r) in robots.iter_mut().enumerate() {
        answers.push(Tagged(i, r.answers.take()));
    }
    let mut out = Driven::default();
    let rounds = robots.iter().map(|r| r.frames.len()).max().unwrap_or(0);
    let timer = tokio::time::sleep_until(start);
    tokio::pin!(timer);
    for k in 0..rounds {
        for i in 0..robots.len() {
            let due = start + robots[i].phase + period * k as u32;
            timer.as_mut().reset(due);
            while Instant::now() < due {
                tokio::select! {
                    biased;
                    () = timer.as_mut() => {}
                    Some(c) = answers.next() => take(&mut robots, c, &mut out),
                }
            }
            send(&mut robots[i], k);
        }
    }
    drain(&mut robots, &mut answers, &mut out).await;
    out.failed += robots
        .iter()
        .map(|r| r.sent.iter().filter(|s| s.is_some()).count() as u64)
        .sum::<u64>();
    out
}

/// Sends frame `k` of `robot`, noting when.
fn send(robot: &mut LoadRobot, k: usize) {
    let Some(frame) = robot.frames.get(k) else {
        return;
    };
    if robot.send.send_data(frame.clone(), false).is_ok() {
        robot.sent[k] = Some(Instant::now());
    }
}

/// Reads answers until every sent observation is answered or the drain time is over.
async fn drain(robots: &mut [LoadRobot], answers: &mut SelectAll<Tagged>, out: &mut Driven) {
    let deadline = Instant::now() + DRAIN;
    let waiting = |robots: &[LoadRobot]| robots.iter().any(|r| r.sent.iter().any(Option::is_some));
    while waiting(robots) {
        match tokio::time::timeout_at(deadline, answers.next()).await {
            Ok(Some(c)) => take(robots, c, out),
            _ => break,
        }
    }
}

/// Takes in a chunk of answers: each pose's latency, each error as a failure.
fn take(robots: &mut [LoadRobot], Chunk(i, chunk): Chunk, out: &mut Driven) {
    let robot = &mut robots[i];
    let Some(Ok(bytes)) = chunk else {
        return;
    };
    robot.pending.extend_from_slice(&bytes);
    while let Some(m) = take_frame(&mut robot.pending) {
        let Ok(m) = pb::ServerMessage::decode(m) else {
            continue;
        };
        let (seq, pose) = match &m.body {
            Some(pb::server_message::Body::Pose(p)) => (p.seq, Some(p)),
            Some(pb::server_message::Body::Error(e)) => (e.seq, None),
            _ => continue,
        };
        let k = seq.wrapping_sub(robot.first_seq) as usize;
        let Some(sent) = robot.sent.get_mut(k).and_then(Option::take) else {
            continue;
        };
        match pose {
            Some(p) => {
                out.latencies.push(sent.elapsed().as_secs_f64() * 1e3);
                out.fixed += u64::from(p.fix.is_some());
            }
            None => out.failed += 1,
        }
    }
}
