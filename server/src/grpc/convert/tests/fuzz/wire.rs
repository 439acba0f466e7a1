//! A protobuf writer for the fuzz properties (the server has no direct prost dependency), so
//! that structured garbage reaches the real decoder byte for byte.

use super::*;
// ---- A protobuf writer (the server has no direct prost dependency), so that structured
// messages can be put on the wire and then mutated byte by byte.

pub(super) fn varint(out: &mut Vec<u8>, mut v: u64) {
    while v >= 0x80 {
        out.push((v as u8) | 0x80);
        v >>= 7;
    }
    out.push(v as u8);
}

pub(super) fn key(out: &mut Vec<u8>, field: u32, wire_type: u8) {
    varint(out, (u64::from(field) << 3) | u64::from(wire_type));
}

pub(super) fn uint(out: &mut Vec<u8>, field: u32, v: u64) {
    key(out, field, 0);
    varint(out, v);
}

pub(super) fn double(out: &mut Vec<u8>, field: u32, v: f64) {
    key(out, field, 1);
    out.extend(v.to_le_bytes());
}

pub(super) fn float(out: &mut Vec<u8>, field: u32, v: f32) {
    key(out, field, 5);
    out.extend(v.to_le_bytes());
}

pub(super) fn bytes(out: &mut Vec<u8>, field: u32, b: &[u8]) {
    key(out, field, 2);
    varint(out, b.len() as u64);
    out.extend(b);
}

pub(super) fn timestamp(t: &prost_types::Timestamp) -> Vec<u8> {
    let mut out = Vec::new();
    // int64 and int32 are sign-extended to 64 bits on the wire.
    uint(&mut out, 1, t.seconds as u64);
    uint(&mut out, 2, i64::from(t.nanos) as u64);
    out
}

pub(super) fn odometry(o: &pb::Odometry) -> Vec<u8> {
    let mut out = Vec::new();
    double(&mut out, 1, o.x);
    double(&mut out, 2, o.y);
    double(&mut out, 3, o.theta);
    let packed: Vec<u8> = o.covariance.iter().flat_map(|c| c.to_le_bytes()).collect();
    bytes(&mut out, 4, &packed);
    out
}

pub(super) fn led(d: &pb::LedDetection) -> Vec<u8> {
    let mut out = Vec::new();
    double(&mut out, 1, d.bearing_x);
    double(&mut out, 2, d.bearing_y);
    double(&mut out, 3, d.bearing_z);
    bytes(&mut out, 4, d.colour.as_bytes());
    float(&mut out, 5, d.area_px);
    double(&mut out, 6, d.sigma);
    out
}

pub(super) fn packed_varints(vs: &[u32]) -> Vec<u8> {
    let mut out = Vec::new();
    for &v in vs {
        varint(&mut out, u64::from(v));
    }
    out
}

pub(super) fn observation_bytes(o: &pb::Observation) -> Vec<u8> {
    let mut out = Vec::new();
    uint(&mut out, 1, o.seq);
    if let Some(t) = &o.capture_time {
        bytes(&mut out, 2, &timestamp(t));
    }
    if let Some(w) = &o.wheel_odometry {
        bytes(&mut out, 3, &odometry(w));
    }
    for d in &o.leds {
        bytes(&mut out, 4, &led(d));
    }
    if let Some(v) = &o.visual_odometry {
        bytes(&mut out, 10, &odometry(v));
    }
    if let Some(s) = &o.visual_odometry_stats {
        let mut m = Vec::new();
        uint(&mut m, 1, u64::from(s.tracked));
        uint(&mut m, 2, u64::from(s.inliers));
        double(&mut m, 3, s.rms_residual_m);
        double(&mut m, 4, s.ceiling_height_m);
        uint(&mut m, 5, u64::from(s.degraded));
        bytes(&mut out, 11, &m);
    }
    if let Some(w) = &o.words {
        let mut m = Vec::new();
        bytes(&mut m, 1, w.vocabulary_id.as_bytes());
        bytes(&mut m, 2, &packed_varints(&w.word));
        bytes(&mut m, 3, &packed_varints(&w.count));
        bytes(&mut out, 20, &m);
    }
    out
}

pub(super) fn hello_bytes(h: &pb::Hello) -> Vec<u8> {
    let mut out = Vec::new();
    bytes(&mut out, 1, h.robot_id.as_bytes());
    bytes(&mut out, 2, h.software_version.as_bytes());
    if let Some(c) = &h.camera {
        let mut m = Vec::new();
        uint(&mut m, 1, u64::from(c.width_px));
        uint(&mut m, 2, u64::from(c.height_px));
        bytes(&mut m, 3, c.distortion_model.as_bytes());
        double(&mut m, 4, c.fx_px);
        double(&mut m, 5, c.fy_px);
        double(&mut m, 6, c.frame_rate_hz);
        bytes(&mut out, 3, &m);
    }
    if let Some(m) = &h.mounting {
        let mut b = Vec::new();
        for (i, v) in [m.camera_x, m.camera_y, m.camera_z, m.roll, m.pitch]
            .into_iter()
            .enumerate()
        {
            double(&mut b, i as u32 + 1, v);
        }
        bytes(&mut out, 4, &b);
    }
    uint(&mut out, 5, h.session);
    if let Some(e) = &h.bearing_errors {
        let mut b = Vec::new();
        double(&mut b, 1, e.calibration_sigma_rad);
        double(&mut b, 2, e.rocking_sigma_rad);
        double(&mut b, 3, e.rocking_time_constant_s);
        bytes(&mut out, 6, &b);
    }
    if let Some(t) = &h.sent_time {
        bytes(&mut out, 7, &timestamp(t));
    }
    out
}

pub(super) fn edge_message_bytes(m: &pb::EdgeMessage) -> Vec<u8> {
    let mut out = Vec::new();
    match &m.body {
        Some(pb::edge_message::Body::Hello(h)) => bytes(&mut out, 1, &hello_bytes(h)),
        Some(pb::edge_message::Body::Observation(o)) => bytes(&mut out, 2, &observation_bytes(o)),
        None => {}
    }
    out
}

/// One gRPC length-prefixed message (uncompressed).
pub(super) fn grpc_frame(payload: &[u8]) -> Vec<u8> {
    let mut out = vec![0];
    out.extend((payload.len() as u32).to_be_bytes());
    out.extend(payload);
    out
}
