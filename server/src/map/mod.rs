//! Landmark maps: the JSON document fleet managers import and export, and its
//! validation.

mod model;
mod validate;

pub use model::{DEFAULT_MAX_LED_SPREAD_M, Landmark, Led, MapDocument, MapSummary, Warning};
pub use validate::{
    MAX_COORD_M, MAX_ID_LEN, MAX_LANDMARKS, MAX_LEDS, MIN_LEDS, check_id, check_landmark,
    check_name, signature, validate_map,
};

#[cfg(test)]
mod tests;
