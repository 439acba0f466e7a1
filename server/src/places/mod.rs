//! Place recognition in the service (the maths is `asterism_localize::places`):
//!
//! - [`models`]: the models built from the stored samples, cached per map and vocabulary, and
//!   the [evidence](BuiltModel::evidence) they give about one observation's words.
//! - [`memory`]: one robot's place memory, deciding on that evidence observation after
//!   observation ([`PlaceView`], published with the pose).

pub mod memory;
pub mod models;

pub use memory::{PlaceEvidence, PlaceLandmarks, PlaceMemory, PlaceView};
pub use models::{BuiltModel, ModelError, PlaceModels, SCORINGS};
