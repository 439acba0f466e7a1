//! Scenario sections that describe the building: the map, the ceiling, its texture and its lamps.

use super::{ScenarioError, finite, in_range, invalid, non_negative, positive};
use asterism_model::map::MapDocument;
use serde::Deserialize;
use std::path::Path;

/// `[map]`: the server's map JSON document, inline (`json = '''{...}'''`) or from a file (`path`).
#[derive(Debug, Clone, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MapSource {
    /// The map JSON document itself. Default: an empty map `sim` with no landmarks.
    pub json: Option<String>,
    /// Path of a map JSON file, relative to the scenario file. Used when `json` is absent. Default none.
    pub path: Option<String>,
    /// σ (m) of the difference between where each LED really is and where the map says it is, drawn once
    /// per LED and axis from the seed. Default 0.002: a tape-and-laser survey of a ceiling is good to a few
    /// millimetres.
    pub survey_sigma_m: f64,
}

impl Default for MapSource {
    fn default() -> Self {
        Self {
            json: None,
            path: None,
            survey_sigma_m: 0.002,
        }
    }
}

impl MapSource {
    /// Parses the map document from `json` or `path` (relative to `base_dir`).
    pub fn load(&self, base_dir: &Path) -> Result<MapDocument, ScenarioError> {
        let (text, origin) = match (&self.json, &self.path) {
            (Some(j), _) => (j.clone(), "map.json".to_string()),
            (None, Some(p)) => {
                let full = base_dir.join(p);
                let text = std::fs::read_to_string(&full).map_err(|source| ScenarioError::Io {
                    path: full.display().to_string(),
                    source,
                })?;
                (text, full.display().to_string())
            }
            (None, None) => return Ok(super::no_map()),
        };
        serde_json::from_str(&text).map_err(|source| ScenarioError::MapJson { origin, source })
    }

    pub(crate) fn validate(&self) -> Result<(), ScenarioError> {
        in_range("map.survey_sigma_m", self.survey_sigma_m, 0.0, 0.1)
    }
}

/// `[ceiling]`: horizontal ceiling planes. A ray hits the lowest region whose polygon contains the hit
/// point, else the default plane. Walls between regions of different height are not drawn.
#[derive(Debug, Clone, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Ceiling {
    /// Height (m) of the ceiling outside every region. Default 2.8: a typical office or lab.
    pub default_height_m: f64,
    /// Regions with their own height. Default none.
    pub regions: Vec<CeilingRegion>,
    /// Tiles drawn on every ceiling plane; defaults in [`Texture`].
    pub texture: Texture,
    /// Dark rectangles (air vents) on the ceiling. Default none.
    pub vents: Vec<Vent>,
}

impl Default for Ceiling {
    fn default() -> Self {
        Self {
            default_height_m: 2.8,
            regions: Vec::new(),
            texture: Texture::default(),
            vents: Vec::new(),
        }
    }
}

impl Ceiling {
    pub(crate) fn validate(&self) -> Result<(), ScenarioError> {
        positive("ceiling.default_height_m", self.default_height_m)?;
        for (i, r) in self.regions.iter().enumerate() {
            let f = format!("ceiling.regions[{i}]");
            positive(&format!("{f}.height_m"), r.height_m)?;
            let poly = r.polygon();
            if poly.len() < 3 {
                return Err(invalid(
                    &f,
                    "needs `rect` or a `polygon` of at least 3 points",
                ));
            }
            finite(&f, &poly.iter().flatten().copied().collect::<Vec<_>>())?;
        }
        for (i, v) in self.vents.iter().enumerate() {
            rect_ok(&format!("ceiling.vents[{i}].rect"), &v.rect)?;
            in_range(
                &format!("ceiling.vents[{i}].reflectance"),
                v.reflectance,
                0.0,
                1.0,
            )?;
        }
        self.texture.validate()
    }
}

/// `[[ceiling.regions]]`: one horizontal ceiling plane over a polygon of the floor plan.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CeilingRegion {
    /// Region name for reports. Default empty.
    #[serde(default)]
    pub name: String,
    /// Height of the plane above the floor (m). Required.
    pub height_m: f64,
    /// Axis-aligned rectangle `[x_min, y_min, x_max, y_max]` (m, map frame); shorthand for a polygon.
    #[serde(default)]
    pub rect: Option<[f64; 4]>,
    /// Polygon vertices `[[x, y], ...]` (m, map frame), used when `rect` is absent.
    #[serde(default)]
    pub polygon: Vec<[f64; 2]>,
}

impl CeilingRegion {
    /// The region's outline as polygon vertices (m).
    pub fn polygon(&self) -> Vec<[f64; 2]> {
        match self.rect {
            Some([x0, y0, x1, y1]) => vec![[x0, y0], [x1, y0], [x1, y1], [x0, y1]],
            None => self.polygon.clone(),
        }
    }
}

/// `[ceiling.texture]`: a grid of ceiling tiles, so visual odometry has corners to track.
#[derive(Debug, Clone, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Texture {
    /// Tile pitch (m). Default 0.6: the standard 600 mm suspended-ceiling tile.
    pub tile_size_m: f64,
    /// Width of the grid bars between tiles (m). Default 0.015: a 15 mm T-bar.
    pub line_width_m: f64,
    /// Reflectance of a tile (0–1). Default 0.8: white mineral-fibre tiles.
    pub tile_reflectance: f64,
    /// Reflectance of the grid bars (0–1). Default 0.45: grey-ish bars in shadow give a clear edge.
    pub line_reflectance: f64,
    /// Tile-to-tile reflectance variation, ± fraction. Default 0.06: tiles age unevenly; gives corners
    /// contrast in every direction.
    pub tile_variation: f64,
    /// Map-frame position (m) of one grid corner. Default `[0, 0]`.
    pub origin_m: [f64; 2],
}

impl Default for Texture {
    fn default() -> Self {
        Self {
            tile_size_m: 0.6,
            line_width_m: 0.015,
            tile_reflectance: 0.8,
            line_reflectance: 0.45,
            tile_variation: 0.06,
            origin_m: [0.0, 0.0],
        }
    }
}

impl Texture {
    pub(crate) fn validate(&self) -> Result<(), ScenarioError> {
        positive("ceiling.texture.tile_size_m", self.tile_size_m)?;
        in_range(
            "ceiling.texture.line_width_m",
            self.line_width_m,
            0.0,
            self.tile_size_m,
        )?;
        in_range(
            "ceiling.texture.tile_reflectance",
            self.tile_reflectance,
            0.0,
            1.0,
        )?;
        in_range(
            "ceiling.texture.line_reflectance",
            self.line_reflectance,
            0.0,
            1.0,
        )?;
        in_range(
            "ceiling.texture.tile_variation",
            self.tile_variation,
            0.0,
            0.5,
        )?;
        finite("ceiling.texture.origin_m", &self.origin_m)
    }
}

/// `[[ceiling.vents]]`: a dark rectangle on whatever ceiling plane it falls on.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Vent {
    /// `[x_min, y_min, x_max, y_max]` (m, map frame). Required.
    pub rect: [f64; 4],
    /// Reflectance (0–1). Default 0.08: a slotted grille shows the dark duct behind it.
    #[serde(default = "vent_reflectance")]
    pub reflectance: f64,
}

fn vent_reflectance() -> f64 {
    0.08
}

/// `[lighting]`: ambient light on the ceiling and the lamp switch (the paper's Table 1 "with"/"without").
#[derive(Debug, Clone, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Lighting {
    /// Whether the fluorescent lamps are on. Default true.
    pub lamps_on: bool,
    /// Irradiance on the ceiling with the lamps on, as DN per second of exposure at gain 1 for a surface of
    /// reflectance 1. Default 6000: a tile then reads ≈ 24 DN at 5 ms — dim, as with the paper's
    /// minimised aperture, yet bright enough for corners.
    pub ambient_on_dn_per_s: f64,
    /// The same with the lamps off (daylight through windows). Default 1500.
    pub ambient_off_dn_per_s: f64,
    /// Flicker depth of the lamp-lit ambient light (0–1), at twice the mains frequency. Default 0.15:
    /// light bounced around a room flickers less than the tubes themselves.
    pub ambient_flicker_depth: f64,
    /// Mains frequency (Hz); lamps flicker at twice this. Default 50 (Europe: the paper's 100 Hz flicker).
    pub mains_hz: f64,
}

impl Default for Lighting {
    fn default() -> Self {
        Self {
            lamps_on: true,
            ambient_on_dn_per_s: 6000.0,
            ambient_off_dn_per_s: 1500.0,
            ambient_flicker_depth: 0.15,
            mains_hz: 50.0,
        }
    }
}

impl Lighting {
    pub(crate) fn validate(&self) -> Result<(), ScenarioError> {
        non_negative("lighting.ambient_on_dn_per_s", self.ambient_on_dn_per_s)?;
        non_negative("lighting.ambient_off_dn_per_s", self.ambient_off_dn_per_s)?;
        in_range(
            "lighting.ambient_flicker_depth",
            self.ambient_flicker_depth,
            0.0,
            1.0,
        )?;
        positive("lighting.mains_hz", self.mains_hz)
    }
}

/// `[[lamps]]`: a fluorescent luminaire, a bright rectangle flush with the ceiling plane it is in.
#[derive(Debug, Clone, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Lamp {
    /// Centre (m, map frame). Default `[0, 0]`.
    pub centre_m: [f64; 2],
    /// Length along the lamp's own x axis and width (m). Default `[1.2, 0.3]`: a 4 ft twin-tube fitting.
    pub size_m: [f64; 2],
    /// Yaw of the lamp's long axis from the map x axis (rad, CCW). Default 0.
    pub yaw_rad: f64,
    /// Relative RGB response of the sensor to the lamp (0–1 each). Default `[1.0, 0.95, 0.85]`: warm white.
    pub colour: [f64; 3],
    /// Mean radiance, as DN per second of exposure at gain 1. Default 60000: 300 DN at 5 ms, saturating,
    /// as a bare tube does on an exposure set for the LEDs.
    pub brightness_dn_per_s: f64,
    /// Flicker depth m (0–1): radiance is `B·(1 + m·cos(2π·2·mains·t + phase))`. Default 0.3: magnetic
    /// ballasts; set 0 for electronic ballasts.
    pub flicker_depth: f64,
    /// Flicker phase (rad) at t = 0. Default 0.
    pub phase_rad: f64,
    /// A dead tube: the fitting stays dark (its housing shows as a dark rectangle). Default false.
    pub failed: bool,
    /// A failing tube blinks: time is cut into intervals of this length (s), and in each the lamp is off
    /// with probability `fault_off_probability`, drawn from the scenario seed (the optical-flow paper's
    /// corridor "with malfunctioning lights"). Default 0: no fault.
    pub fault_interval_s: f64,
    /// Probability (0–1) that a failing lamp is off during one `fault_interval_s`. Default 0.
    pub fault_off_probability: f64,
}

impl Default for Lamp {
    fn default() -> Self {
        Self {
            centre_m: [0.0, 0.0],
            size_m: [1.2, 0.3],
            yaw_rad: 0.0,
            colour: [1.0, 0.95, 0.85],
            brightness_dn_per_s: 60000.0,
            flicker_depth: 0.3,
            phase_rad: 0.0,
            failed: false,
            fault_interval_s: 0.0,
            fault_off_probability: 0.0,
        }
    }
}

impl Lamp {
    pub(crate) fn validate(&self, i: usize) -> Result<(), ScenarioError> {
        let f = format!("lamps[{i}]");
        finite(&format!("{f}.centre_m"), &self.centre_m)?;
        positive(&format!("{f}.size_m[0]"), self.size_m[0])?;
        positive(&format!("{f}.size_m[1]"), self.size_m[1])?;
        finite(&format!("{f}.yaw_rad"), &[self.yaw_rad, self.phase_rad])?;
        for c in self.colour {
            in_range(&format!("{f}.colour"), c, 0.0, 1.0)?;
        }
        non_negative(
            &format!("{f}.brightness_dn_per_s"),
            self.brightness_dn_per_s,
        )?;
        in_range(&format!("{f}.flicker_depth"), self.flicker_depth, 0.0, 1.0)?;
        non_negative(&format!("{f}.fault_interval_s"), self.fault_interval_s)?;
        in_range(
            &format!("{f}.fault_off_probability"),
            self.fault_off_probability,
            0.0,
            1.0,
        )?;
        if self.fault_off_probability > 0.0 && self.fault_interval_s <= 0.0 {
            return Err(invalid(
                &format!("{f}.fault_interval_s"),
                "must be positive when fault_off_probability is set",
            ));
        }
        Ok(())
    }

    /// Whether the lamp (number `index` in `[[lamps]]`) gives light at time `t_s` (s) in a
    /// scenario seeded with `seed`: not failed, and not in one of its blinking fault's off intervals.
    pub fn is_lit(&self, index: usize, seed: u64, t_s: f64) -> bool {
        if self.failed {
            return false;
        }
        if self.fault_off_probability <= 0.0 {
            return true;
        }
        let interval = (t_s / self.fault_interval_s).floor() as i64 as u64;
        let h = splitmix64(seed ^ splitmix64(index as u64 ^ splitmix64(interval)));
        // top 53 bits as a uniform number in [0, 1)
        let u = (h >> 11) as f64 / (1u64 << 53) as f64;
        u >= self.fault_off_probability
    }
}

/// SplitMix64's output function: a well-mixed 64-bit hash of `x`.
fn splitmix64(x: u64) -> u64 {
    let mut z = x.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

fn rect_ok(field: &str, r: &[f64; 4]) -> Result<(), ScenarioError> {
    finite(field, r)?;
    if r[0] < r[2] && r[1] < r[3] {
        Ok(())
    } else {
        Err(invalid(field, "needs x_min < x_max and y_min < y_max"))
    }
}
