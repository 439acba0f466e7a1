//! The designs of the `places` suite: the TF-IDF paper's three rooms and ten generated rooms, each
//! with its places' panorama spots and its control spots.

use std::path::Path;

use asterism_edge::sim::scenario::{Lamp, Scenario, Vent};
use asterism_edge::sim::scenarios;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// One place of a design: its id and the panorama spots (x m, y m); the first trains.
pub struct PlaceDef {
    /// Place id.
    pub id: String,
    /// Panorama spots (m); the first is the training spot.
    pub spots: Vec<[f64; 2]>,
    /// Spots whose panorama is rendered in the rearranged scenario.
    pub rearranged: Vec<usize>,
}

/// A design: scenarios (the normal one and, for rearranged panoramas, a changed one), places,
/// controls.
pub struct Design {
    /// `paper` or `ten-rooms`.
    pub name: &'static str,
    /// The building.
    pub scenario: Scenario,
    /// The building with the rearranged room.
    pub rearranged: Scenario,
    /// Its places.
    pub places: Vec<PlaceDef>,
    /// Control spots (m), in no place.
    pub controls: Vec<[f64; 2]>,
    /// Offset (m) of the off-path panorama from each place's training spot: a metre, inside the
    /// room.
    pub off_path_m: [f64; 2],
}

pub(super) fn place(id: &str, spots: &[[f64; 2]], rearranged: &[usize]) -> PlaceDef {
    PlaceDef {
        id: id.into(),
        spots: spots.to_vec(),
        rearranged: rearranged.to_vec(),
    }
}

/// The paper's design on `scenarios/places.toml`.
pub fn paper() -> anyhow::Result<Design> {
    let scenario = Scenario::parse(scenarios::PLACES, Path::new("."))?;
    // Robot Lab #4 "with some of the chairs rearranged": two of its tubes moved and turned, its
    // vent moved.
    let mut rearranged = scenario.clone();
    let robot_lab = |l: &Lamp| l.centre_m[0] < 6.0 && l.centre_m[1] < 6.0;
    for l in rearranged.lamps.iter_mut().filter(|l| robot_lab(l)).take(2) {
        l.centre_m[1] += 0.6;
        l.yaw_rad = std::f64::consts::FRAC_PI_2;
    }
    for v in rearranged
        .ceiling
        .vents
        .iter_mut()
        .filter(|v| v.rect[2] < 6.0 && v.rect[1] > 2.0)
    {
        v.rect = [
            v.rect[0] + 1.2,
            v.rect[1] - 0.6,
            v.rect[2] + 1.2,
            v.rect[3] - 0.6,
        ];
    }
    Ok(Design {
        name: "paper",
        scenario,
        rearranged,
        places: vec![
            place(
                "robot-lab",
                &[[3.0, 3.0], [2.2, 2.4], [3.8, 3.6], [2.5, 3.8]],
                &[3],
            ),
            place(
                "north-lab",
                &[[9.0, 3.0], [8.3, 2.3], [9.8, 3.7], [8.5, 3.9], [9.6, 2.2]],
                &[],
            ),
            place(
                "lobby",
                &[[15.0, 3.0], [14.2, 2.3], [15.8, 3.7], [14.4, 3.8]],
                &[],
            ),
        ],
        controls: vec![[4.5, 7.2], [13.5, 7.2]],
        off_path_m: [0.0, 1.0],
    })
}

/// Ten generated rooms in a row (6 × 6 m each, seeded fixtures) and an unfurnished control room.
///
/// Every room takes a main and a second kind of luminaire from [`LUMINAIRES`] with a colour and a
/// brightness of its own, and vents of one size: rooms share the tiles (the paper's shared floor and
/// wall colours) and differ in what hangs from the ceiling.
pub fn ten_rooms() -> anyhow::Result<Design> {
    let mut s = Scenario::parse(scenarios::PLACES, Path::new("."))?;
    s.lamps.clear();
    s.ceiling.vents.clear();
    let mut rng = ChaCha8Rng::seed_from_u64(2024);
    let mut places = Vec::new();
    for r in 0..10 {
        let x0 = 6.0 * r as f64;
        for (kind, count) in [
            (
                rng.random_range(0..LUMINAIRES.len()),
                rng.random_range(2..=4),
            ),
            (
                rng.random_range(0..LUMINAIRES.len()),
                rng.random_range(0..=2),
            ),
        ] {
            let (size_m, yaw_rad) = LUMINAIRES[kind];
            let colour = COLOURS[rng.random_range(0..COLOURS.len())];
            let brightness_dn_per_s = if rng.random_range(0..2) == 0 {
                60000.0
            } else {
                30000.0
            };
            for _ in 0..count {
                s.lamps.push(Lamp {
                    centre_m: [x0 + rng.random_range(0.8..5.2), rng.random_range(0.8..5.2)],
                    size_m,
                    yaw_rad,
                    colour,
                    brightness_dn_per_s,
                    ..Lamp::default()
                });
            }
        }
        let [hx, hy] = VENTS[rng.random_range(0..VENTS.len())];
        for _ in 0..rng.random_range(1..=3) {
            let (cx, cy) = (x0 + rng.random_range(1.0..5.0), rng.random_range(1.0..5.0));
            s.ceiling.vents.push(Vent {
                rect: [cx - hx, cy - hy, cx + hx, cy + hy],
                reflectance: 0.08,
            });
        }
        places.push(place(
            &format!("room-{r:02}"),
            &[[x0 + 3.0, 3.0], [x0 + 2.3, 2.4], [x0 + 3.7, 3.6]],
            &[],
        ));
    }
    s.validate()?;
    Ok(Design {
        name: "ten-rooms",
        rearranged: s.clone(),
        scenario: s,
        places,
        controls: vec![[63.0, 3.0], [62.4, 2.2]],
        off_path_m: [1.0, 0.0],
    })
}

/// Luminaire shapes of the generated rooms: size (m) and yaw (rad).
const LUMINAIRES: [([f64; 2], f64); 6] = [
    ([1.2, 0.3], 0.0),                         // twin tube
    ([1.2, 0.6], 0.0),                         // wide fitting
    ([0.6, 0.6], std::f64::consts::FRAC_PI_4), // square panel, diagonal
    ([0.3, 0.3], 0.0),                         // downlight
    ([2.4, 0.15], 0.0),                        // long strip
    ([0.6, 0.6], 0.0),                         // square panel, square-on
];

/// Lamp colours (relative RGB): warm, cool, amber, neutral, green-tinted.
const COLOURS: [[f64; 3]; 5] = [
    [1.0, 0.9, 0.75],
    [0.8, 0.9, 1.0],
    [1.0, 0.75, 0.4],
    [1.0, 1.0, 1.0],
    [0.8, 1.0, 0.8],
];

/// Vent half-sizes (m): small grille, square, large, slot.
const VENTS: [[f64; 2]; 4] = [[0.15, 0.15], [0.3, 0.3], [0.6, 0.6], [0.6, 0.1]];
