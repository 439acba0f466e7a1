//! The immutable, pre-indexed form of a map that robot actors localize
//! against. Built once per map version and shared through `Arc`.

use std::collections::HashMap;

use asterism_localize::locate::{
    IndexError, IndexParams, LandmarkIndex, MapLandmark, map_landmarks, palette_of,
};
use asterism_model::map::MapDocument;

/// A map ready for identification.
#[derive(Debug)]
pub struct MapSnapshot {
    /// Map id.
    pub id: String,
    /// Version of the stored map this was built from.
    pub version: i64,
    /// Palette index of each colour name.
    pub palette: HashMap<String, u16>,
    /// The identification index.
    pub index: LandmarkIndex,
    /// The map's own LED survey σ (m), when its document declares one.
    pub survey_sigma_m: Option<f64>,
    /// The landmarks the index was built from, in document order.
    landmarks: Vec<MapLandmark>,
    /// Index parameters of the map.
    params: IndexParams,
}

impl MapSnapshot {
    /// Builds the snapshot of a validated document; fails when the document
    /// breaks a rule of the identification index.
    pub fn build(doc: &MapDocument, version: i64) -> Result<Self, IndexError> {
        let palette = palette_of(doc);
        let landmarks = map_landmarks(doc, &palette);
        let params = IndexParams {
            max_led_spread_m: doc.max_led_spread_m,
            ..IndexParams::default()
        };
        Ok(Self {
            id: doc.id.clone(),
            version,
            survey_sigma_m: doc.survey_sigma_m,
            palette,
            index: LandmarkIndex::new(landmarks.clone(), &params)?,
            landmarks,
            params,
        })
    }

    /// An identification index of only the landmarks `ids` (a place's), so that landmarks whose
    /// colour signature repeats in other places are told apart by the place. `None` when none of
    /// the ids is a landmark of the map.
    pub fn subset(&self, ids: &[String]) -> Option<LandmarkIndex> {
        let picked: Vec<MapLandmark> = self
            .landmarks
            .iter()
            .filter(|l| ids.contains(&l.id))
            .cloned()
            .collect();
        if picked.is_empty() {
            return None;
        }
        LandmarkIndex::new(picked, &self.params).ok()
    }
}
