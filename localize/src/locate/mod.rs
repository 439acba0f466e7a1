//! Landmark identification and pose solving from ceiling LED bearings (SCL paper §3.2).
//!
//! Pure maths: plain structs and functions over nalgebra, no I/O. The pipeline, run once per observation:
//!
//! 1. [`bearing`]: intersect each detection's bearing with a horizontal ceiling plane, giving the LED's
//!    horizontal position in the robot base frame and its 2×2 covariance.
//! 2. [`identify()`]: group those points into clusters, match clusters to map landmarks by colour signature
//!    and inter-LED distances through a [`LandmarkIndex`] built once per map version, assign detections
//!    to LEDs, reject clusters whose geometry does not fit, resolve look-alike landmarks with the predicted
//!    pose, and identify lone LEDs by gating against the prediction; with the robot's IR reach
//!    ([`reach`]), lone LEDs and weak or competing matches only for landmarks its trigger can
//!    light from there.
//! 3. [`solver`]: the paper's closed form (eqs. 1–3) for two LEDs and a weighted least-squares rigid fit
//!    for more, each with a covariance.
//!
//! [`params`] holds the tuning of identification, [`signature`] the colour multiset type.
//!
//! Frames (ROS REP-103): map frame x, y on the floor, z up, floor at z = 0; robot base frame x forward,
//! y left, z up, origin on the floor; a pose is (x, y, θ) with θ counter-clockwise, wrapped to (−π, π].
//! Units are SI: metres and radians.

mod bearing;
mod cluster;
mod identify;
mod index;
mod matching;
mod params;
mod point;
mod reach;
mod select;
mod signature;
mod solver;
pub mod tilt;

#[cfg(test)]
mod tests;

use std::collections::HashMap;

use asterism_model::map::MapDocument;
use nalgebra::Vector3;

pub use bearing::{BearingError, BearingParams, PlanePoint, Ray};
pub use identify::{Identification, RejectCounts, Sighting, identify};
pub use index::{IndexError, IndexParams, LandmarkIndex, LandmarkInfo};
pub use params::{IdentifyParams, ParamError};
pub use point::PointSighting;
pub use reach::IrReach;
pub(crate) use signature::MAX_LEDS_PER_LANDMARK;
pub use signature::Signature;
pub use solver::{Fix, SolverParams};

/// One LED of a map landmark.
#[derive(Debug, Clone, PartialEq)]
pub struct MapLed {
    /// Palette index of the LED's colour (the edge labels detections with the same palette).
    pub colour: u16,
    /// Position of the LED's centre in the map frame, metres (z is its height above the floor).
    pub position: Vector3<f64>,
}

/// A landmark of the a-priori map: a cluster of two or more coloured LEDs on the ceiling.
#[derive(Debug, Clone, PartialEq)]
pub struct MapLandmark {
    /// The user's id for the landmark (`scl-07`).
    pub id: String,
    /// The landmark's LEDs; the position of an LED in this list is its "LED index" everywhere in `locate`.
    pub leds: Vec<MapLed>,
}

/// Palette index of each colour name of `doc`.
pub fn palette_of(doc: &MapDocument) -> HashMap<String, u16> {
    doc.palette
        .iter()
        .zip(0u16..)
        .map(|(name, i)| (name.clone(), i))
        .collect()
}

/// The landmarks of `doc` in the maths' terms (colours as indices of `palette`, `u16::MAX` for a
/// colour not in it).
pub fn map_landmarks(doc: &MapDocument, palette: &HashMap<String, u16>) -> Vec<MapLandmark> {
    doc.landmarks
        .iter()
        .map(|l| MapLandmark {
            id: l.id.clone(),
            leds: l
                .leds
                .iter()
                .map(|d| MapLed {
                    colour: palette.get(&d.colour).copied().unwrap_or(u16::MAX),
                    position: Vector3::new(d.x, d.y, d.z),
                })
                .collect(),
        })
        .collect()
}

/// One LED blob seen by the robot's camera, already undistorted and turned into a bearing by the edge.
#[derive(Debug, Clone, PartialEq)]
pub struct Detection {
    /// Unit vector in the robot base frame from the camera's optical centre towards the LED (z > 0 is up).
    pub bearing: Vector3<f64>,
    /// Palette index of the blob's colour.
    pub colour: u16,
    /// Blob area in pixels (the paper's cluster filter rejects blobs of implausible size).
    pub area_px: f32,
    /// 1-σ angular uncertainty of the bearing, radians, isotropic about the bearing direction.
    pub sigma_rad: f64,
}
