//! Landmark maps: the JSON document fleet managers import and export (and a simulator scenario
//! carries), and its one validator.

mod document;
mod validate;

pub use document::{DEFAULT_MAX_LED_SPREAD_M, Landmark, Led, MapDocument, MapSummary, Warning};
pub use validate::{
    MAX_COORD_M, MAX_HEIGHT_M, MAX_ID_LEN, MAX_LANDMARKS, MAX_LED_HEIGHT_SPREAD_M, MAX_LEDS,
    MAX_NAME_LEN, MAX_PALETTE, MAX_SPREAD_M, MAX_SURVEY_SIGMA_M, MIN_LED_SEPARATION_M, MIN_LEDS,
    check_id, check_landmark, check_name, signature, validate_map,
};

#[cfg(test)]
mod tests;
