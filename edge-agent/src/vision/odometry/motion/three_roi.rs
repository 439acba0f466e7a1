//! The three-ROI optical-flow motion of Rusdinar & Kim (eqs. 5–10) and their step model
//! (eqs. 12–13), kept as a reference to compare against [`super::estimate_motion`].
//!
//! Everything is in pixels, with the vision module's convention: origin at the centre of the
//! top-left pixel, x to the right, y down. The image centre is `((w − 1)/2, (h − 1)/2)`, which is
//! the paper's `(width/2, height/2)` measured from the top-left pixel's corner. Angles are positive
//! from +x towards +y of the pixel axes (clockwise as seen on screen).
//!
//! ROI layout (the paper's Figs. 3–4: the front ROI at the top of the image, one ROI at each side;
//! the image top is the robot's front):
//! - `Left`: the full-height band `x < side_fraction · w` at the image's left edge;
//! - `Right`: the full-height band `x ≥ (1 − side_fraction) · w` at the right edge;
//! - `Front`: the top-centre band between them, `y < front_fraction · h`.
//!
//! (x, y measured from the image's top-left corner.) Points outside all three are ignored.
//! With the camera looking up and the image top towards the robot's front, the pixel axes are the
//! robot's (x forward, y left) axes rotated by −90° (no mirror): image right is the robot's left,
//! and the pixel-frame rotation ω of ceiling features equals −Δθ, minus the robot's
//! counter-clockwise yaw.
//!
//! The paper assumes the robot either drives straight or turns in place. Under a pure rotation ω
//! about the image centre, each ROI's ω_i is exact; under a pure forward (vertical) translation
//! with features placed symmetrically about the vertical centre line, the side ROIs' spurious
//! rotations cancel and the front's is zero. Mixed motions, or sideways translation, bias ω.

use super::{MotionError, Point2, all_finite, cross, dot, rotate, sub};

/// One of the paper's three regions of interest, named by the image side it covers.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Roi {
    /// Full-height band at the image's left edge (the robot's right with an upward camera).
    Left,
    /// Top-centre band (ahead of the robot).
    Front,
    /// Full-height band at the image's right edge (the robot's left with an upward camera).
    Right,
}

/// Layout and acceptance of the three ROIs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ThreeRoiParams {
    /// Width of each side band as a fraction of the image width, in (0, 0.5).
    pub side_fraction: f64,
    /// Height of the front band as a fraction of the image height, in (0, 0.5].
    pub front_fraction: f64,
    /// Minimum number of tracked points (by their position at t−1) in every ROI (at least 1).
    pub min_points: usize,
}

impl Default for ThreeRoiParams {
    fn default() -> Self {
        Self {
            side_fraction: 0.25,
            front_fraction: 0.3,
            min_points: 3,
        }
    }
}

/// The flow in one ROI (pixels, rad).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RoiFlow {
    /// The region.
    pub roi: Roi,
    /// Tracked points in it.
    pub points: usize,
    /// Centroid of its points at t−1, px: the paper's ROI centre (x_r, y_r).
    pub centroid_px: Point2,
    /// R of eq. 6: distance from the image centre to the centroid, px.
    pub radius_px: f64,
    /// V_i: mean flow `next − prev` of its points, px per frame.
    pub mean_flow_px: Point2,
    /// V⊥ of eq. 7: component of V_i along the tangent `S r̂` (r̂ the unit radius), px.
    pub v_perp_px: f64,
    /// ω_i = V⊥ / R of eq. 5 (first order: equals sin ω under a pure rotation ω), rad.
    pub omega_eq5_rad: f64,
    /// Exact angle swept about the image centre from the centroid `r` to `r + V_i`:
    /// `atan2(r × V, |r|² + r · V)`; agrees with eq. 5 to first order in ω, rad.
    pub omega_rad: f64,
}

/// Result of [`three_roi_motion`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ThreeRoiMotion {
    /// The image centre, px.
    pub centre_px: Point2,
    /// Per-ROI flow, in the order left, front, right.
    pub rois: [RoiFlow; 3],
    /// ω: mean of the three exact [`RoiFlow::omega_rad`], rad per frame.
    pub omega_rad: f64,
    /// Mean of the three eq. 5 rates [`RoiFlow::omega_eq5_rad`], rad per frame.
    pub omega_eq5_rad: f64,
    /// Displacement of the image centre after removing the rotation, `(x_u − x_c, y_u − y_c)`, px.
    pub translation_px: Point2,
    /// l of eq. 10: length of `translation_px`, px.
    pub l_px: f64,
}

/// The paper's three-ROI motion from tracked pixel positions `prev_px[i]` (t−1) → `next_px[i]` (t)
/// in an image of `image_size = (width, height)` pixels.
///
/// Per ROI: V_i = mean flow, r = centroid − centre, V⊥ = (r × V_i)/|r| (eq. 7 written with a cross
/// product: the paper's `V cos φ` with φ from eqs. 8–9 is the projection of V_i on the tangent
/// direction, which is exactly `r̂ × V_i`), ω_i = V⊥/R (eq. 5) and the exact swept angle. Then ω is
/// the mean over the three ROIs, and the translation (eq. 10) is that of the image centre under the
/// model `p' = c + R(ω)(p − c) + l`, fitted by means over all ROI points:
/// `l = mean(p') − c − R(ω)(mean(p) − c)`.
pub fn three_roi_motion(
    prev_px: &[Point2],
    next_px: &[Point2],
    image_size: (u32, u32),
    roi: &ThreeRoiParams,
) -> Result<ThreeRoiMotion, MotionError> {
    check_inputs(prev_px, next_px, image_size, roi)?;
    let (w, h) = (f64::from(image_size.0), f64::from(image_size.1));
    let centre = [(w - 1.0) / 2.0, (h - 1.0) / 2.0];
    let regions: Vec<Option<Roi>> = prev_px.iter().map(|p| classify(*p, w, h, roi)).collect();
    let flows = [Roi::Left, Roi::Front, Roi::Right]
        .map(|which| roi_flow(which, prev_px, next_px, &regions, centre, roi.min_points));
    let rois = [flows[0]?, flows[1]?, flows[2]?];
    let omega_rad = rois.iter().map(|r| r.omega_rad).sum::<f64>() / 3.0;
    let omega_eq5_rad = rois.iter().map(|r| r.omega_eq5_rad).sum::<f64>() / 3.0;
    let used: Vec<usize> = (0..prev_px.len())
        .filter(|&i| regions[i].is_some())
        .collect();
    let mean_prev = mean(used.iter().map(|&i| prev_px[i]));
    let mean_next = mean(used.iter().map(|&i| next_px[i]));
    let rotated = rotate(omega_rad, sub(mean_prev, centre));
    let translation_px = sub(sub(mean_next, centre), rotated);
    Ok(ThreeRoiMotion {
        centre_px: centre,
        rois,
        omega_rad,
        omega_eq5_rad,
        translation_px,
        l_px: dot(translation_px, translation_px).sqrt(),
    })
}

/// Rejects mismatched or non-finite inputs and out-of-range parameters.
fn check_inputs(
    prev_px: &[Point2],
    next_px: &[Point2],
    image_size: (u32, u32),
    roi: &ThreeRoiParams,
) -> Result<(), MotionError> {
    if prev_px.len() != next_px.len() {
        return Err(MotionError::LengthMismatch {
            src: prev_px.len(),
            dst: next_px.len(),
        });
    }
    if image_size.0 == 0 || image_size.1 == 0 {
        return Err(MotionError::InvalidParam("image_size"));
    }
    if !(roi.side_fraction > 0.0 && roi.side_fraction < 0.5) {
        return Err(MotionError::InvalidParam("side_fraction"));
    }
    if !(roi.front_fraction > 0.0 && roi.front_fraction <= 0.5) {
        return Err(MotionError::InvalidParam("front_fraction"));
    }
    if roi.min_points == 0 {
        return Err(MotionError::InvalidParam("min_points"));
    }
    match (0..prev_px.len()).find(|&i| !all_finite(&[prev_px[i], next_px[i]])) {
        Some(index) => Err(MotionError::NonFinite { index }),
        None => Ok(()),
    }
}

/// The ROI containing pixel `p` (see the module docs), or `None`.
fn classify(p: Point2, w: f64, h: f64, roi: &ThreeRoiParams) -> Option<Roi> {
    // Fractions of the image measured from its top-left corner, in [0, 1) inside the image.
    let (u, v) = ((p[0] + 0.5) / w, (p[1] + 0.5) / h);
    if !(0.0..1.0).contains(&u) || !(0.0..1.0).contains(&v) {
        None
    } else if u < roi.side_fraction {
        Some(Roi::Left)
    } else if u >= 1.0 - roi.side_fraction {
        Some(Roi::Right)
    } else if v < roi.front_fraction {
        Some(Roi::Front)
    } else {
        None
    }
}

/// The flow of one ROI (eqs. 5–7), or [`MotionError::EmptyRoi`].
fn roi_flow(
    which: Roi,
    prev_px: &[Point2],
    next_px: &[Point2],
    regions: &[Option<Roi>],
    centre: Point2,
    min_points: usize,
) -> Result<RoiFlow, MotionError> {
    let idx: Vec<usize> = (0..prev_px.len())
        .filter(|&i| regions[i] == Some(which))
        .collect();
    if idx.len() < min_points {
        return Err(MotionError::EmptyRoi {
            roi: which,
            points: idx.len(),
            need: min_points,
        });
    }
    let centroid_px = mean(idx.iter().map(|&i| prev_px[i]));
    let mean_flow_px = mean(idx.iter().map(|&i| sub(next_px[i], prev_px[i])));
    let r = sub(centroid_px, centre);
    // Eq. 6; the band layout keeps every centroid strictly off the centre, so R > 0.
    let radius_px = dot(r, r).sqrt();
    // Eq. 7: V cos φ = V · (S r̂) = r̂ × V.
    let v_perp_px = cross(r, mean_flow_px) / radius_px;
    Ok(RoiFlow {
        roi: which,
        points: idx.len(),
        centroid_px,
        radius_px,
        mean_flow_px,
        v_perp_px,
        omega_eq5_rad: v_perp_px / radius_px, // eq. 5
        omega_rad: cross(r, mean_flow_px).atan2(dot(r, r) + dot(r, mean_flow_px)),
    })
}

/// Mean of a non-empty sequence of points.
fn mean(points: impl Iterator<Item = Point2>) -> Point2 {
    let (sum, n) = points.fold(([0.0, 0.0], 0usize), |(s, n), p| {
        ([s[0] + p[0], s[1] + p[1]], n + 1)
    });
    let n = n.max(1) as f64;
    [sum[0] / n, sum[1] / n]
}

/// The paper's step (eqs. 12–13).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PaperStep {
    /// v_p = l / t_s (eq. 13), in the unit of `l` per second.
    pub speed_per_s: f64,
    /// s = l + v_p t_b (eq. 12), in the unit of `l`.
    pub step: f64,
}

/// The paper's translation step: the displacement `l` (px, or m once scaled) measured over the
/// sampling time `t_s_s` (s), extrapolated over the processing loop time `t_b_s` (s) at the
/// measured speed: `v_p = l/t_s` (eq. 13), `s = l + v_p t_b` (eq. 12; the paper's "l is defined by
/// (11)" means eq. 10). Errors unless `t_s_s > 0`, `t_b_s ≥ 0` and all are finite.
pub fn paper_step(l: f64, t_s_s: f64, t_b_s: f64) -> Result<PaperStep, MotionError> {
    if !l.is_finite() {
        return Err(MotionError::InvalidParam("l"));
    }
    if !(t_s_s > 0.0 && t_s_s.is_finite()) {
        return Err(MotionError::InvalidParam("t_s_s"));
    }
    if !(t_b_s >= 0.0 && t_b_s.is_finite()) {
        return Err(MotionError::InvalidParam("t_b_s"));
    }
    let speed_per_s = l / t_s_s; // eq. 13
    Ok(PaperStep {
        speed_per_s,
        step: l + speed_per_s * t_b_s, // eq. 12
    })
}

#[cfg(test)]
mod tests;
