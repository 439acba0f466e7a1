//! `asterism-edge calibrate-colors`: learns the LED colour palette from
//! frames of known landmarks and saves it for the detector.
//!
//! The frames come either from a simulated robot parked under each landmark
//! of a scenario (`--scenario`), or from a robot's own camera: a labels file
//! (`--labels labels.json`) lists frames taken under known landmarks and
//! where each LED is in them:
//!
//! ```json
//! [{"image": "frame-0001.png", "leds": [{"x": 312.5, "y": 240.0, "colour": "red"}]}]
//! ```
//!
//! Image paths are relative to the labels file; pixel coordinates have their
//! origin at the top-left pixel's centre. The palette is written as JSON
//! (`--out`), and with `--config edge.toml` the robot's configuration is
//! pointed at it (`[detector] palette = …`), keeping the rest of the file,
//! comments included, as it was.

use std::path::{Path, PathBuf};

use anyhow::Context;
use nalgebra::Vector2;
use serde::Deserialize;

use crate::vision::{LabelledFrame, LabelledLed, Palette, PaletteParams, learn_palette};

/// `asterism-edge calibrate-colors`.
#[derive(Debug, clap::Args)]
pub struct CalibrateArgs {
    /// Frames from a simulated robot parked under each landmark of this
    /// scenario (file or built-in name).
    #[arg(long, conflicts_with = "labels", required_unless_present = "labels")]
    pub scenario: Option<String>,
    /// Frames from the robot's camera: a labels JSON listing images and
    /// their LEDs' pixel positions and colours.
    #[arg(long)]
    pub labels: Option<PathBuf>,
    /// Output palette file (default: palette.json next to --config).
    #[arg(long, required_unless_present = "config")]
    pub out: Option<PathBuf>,
    /// The edge configuration to point at the palette.
    #[arg(long)]
    pub config: Option<PathBuf>,
}

/// Learns the palette, writes it, and points `--config` at it.
pub fn run(args: CalibrateArgs) -> anyhow::Result<()> {
    let palette = match (&args.scenario, &args.labels) {
        (Some(s), _) => crate::agent::calibrate_colours(&super::load_scenario(s)?)?,
        (None, Some(l)) => palette_from_labels(l)?,
        (None, None) => anyhow::bail!("calibrate-colors needs --scenario or --labels"),
    };
    let out = match (args.out, &args.config) {
        (Some(o), _) => o,
        (None, Some(c)) => c.with_file_name("palette.json"),
        (None, None) => anyhow::bail!("calibrate-colors needs --out or --config"),
    };
    write_palette(&palette, &out)?;
    eprintln!(
        "palette with {} colours written to {}",
        palette.classes.len(),
        out.display()
    );
    if let Some(c) = args.config {
        point_config_at(&c, &out)?;
        eprintln!("{}: [detector] palette = {}", c.display(), out.display());
    }
    Ok(())
}

/// Most frames a labels file may list.
pub const MAX_LABELLED_FRAMES: usize = 10_000;

/// One labelled frame of a labels file.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LabelEntry {
    /// Image file, relative to the labels file.
    pub image: PathBuf,
    /// The LEDs in view.
    pub leds: Vec<LabelPoint>,
}

/// One LED of a labelled frame.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LabelPoint {
    /// Column of the LED's centre, pixels.
    pub x: f64,
    /// Row of the LED's centre, pixels.
    pub y: f64,
    /// The map palette's colour name.
    pub colour: String,
}

/// Learns a palette from the frames a labels file lists. Errors name the
/// labels file, the entry and the image.
pub fn palette_from_labels(labels: &Path) -> anyhow::Result<Palette> {
    let text =
        std::fs::read_to_string(labels).with_context(|| format!("labels {}", labels.display()))?;
    let mut de = serde_json::Deserializer::from_str(&text);
    let entries: Vec<LabelEntry> = serde_path_to_error::deserialize(&mut de)
        .with_context(|| format!("labels {}", labels.display()))?;
    anyhow::ensure!(
        !entries.is_empty() && entries.len() <= MAX_LABELLED_FRAMES,
        "labels {}: must list 1 to {MAX_LABELLED_FRAMES} frames, got {}",
        labels.display(),
        entries.len()
    );
    let base = labels.parent().unwrap_or(Path::new("."));
    let mut frames = Vec::with_capacity(entries.len());
    for (i, entry) in entries.iter().enumerate() {
        let path = base.join(&entry.image);
        let img = image::open(&path)
            .with_context(|| {
                format!(
                    "labels {} [{i}]: image {}",
                    labels.display(),
                    path.display()
                )
            })?
            .to_rgb8();
        let leds = entry
            .leds
            .iter()
            .map(|l| LabelledLed {
                position_px: Vector2::new(l.x, l.y),
                colour: l.colour.clone(),
            })
            .collect();
        frames.push((img.width(), img.height(), img.into_raw(), leds));
    }
    let labelled: Vec<LabelledFrame<'_>> = frames
        .iter()
        .map(|(width, height, rgb, leds)| LabelledFrame {
            rgb,
            width: *width,
            height: *height,
            leds: Vec::clone(leds),
        })
        .collect();
    learn_palette(&labelled, &PaletteParams::default())
        .with_context(|| format!("labels {}", labels.display()))
}

/// Writes `palette` as JSON to `out`.
pub fn write_palette(palette: &Palette, out: &Path) -> anyhow::Result<()> {
    let json = serde_json::to_string_pretty(palette)?;
    write_atomically(out, json.as_bytes()).with_context(|| format!("palette {}", out.display()))
}

/// Points the edge configuration at `palette` (`[detector] palette`),
/// keeping every other line of the file. The path is written relative to the
/// configuration's folder when it lies inside it.
pub fn point_config_at(config: &Path, palette: &Path) -> anyhow::Result<()> {
    let text =
        std::fs::read_to_string(config).with_context(|| format!("config {}", config.display()))?;
    let mut doc: toml_edit::DocumentMut = text
        .parse()
        .with_context(|| format!("config {}", config.display()))?;
    let base = config.parent().unwrap_or(Path::new("."));
    let shown = palette
        .strip_prefix(base)
        .unwrap_or(palette)
        .to_string_lossy()
        .into_owned();
    let detector = doc
        .entry("detector")
        .or_insert_with(toml_edit::table)
        .as_table_like_mut()
        .with_context(|| format!("config {}: `detector` is not a table", config.display()))?;
    detector.insert("palette", toml_edit::value(shown));
    write_atomically(config, doc.to_string().as_bytes())
        .with_context(|| format!("config {}", config.display()))
}

/// Writes through a temporary file in the same folder and renames it over
/// `path`, so a crash leaves either the old or the new file.
fn write_atomically(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    let mut tmp = path.as_os_str().to_owned();
    tmp.push(".tmp");
    let tmp = PathBuf::from(tmp);
    std::fs::write(&tmp, bytes)?;
    std::fs::rename(&tmp, path)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_config_gains_the_palette_and_keeps_its_comments() {
        let dir = tempfile::tempdir().unwrap();
        let config = dir.path().join("edge.toml");
        let original =
            "# robot 7\n[server]\nurl = \"http://x:1\" # the fleet server\nrobot_id = \"r7\"\n";
        std::fs::write(&config, original).unwrap();
        point_config_at(&config, &dir.path().join("palette.json")).unwrap();
        let text = std::fs::read_to_string(&config).unwrap();
        assert!(text.starts_with(original), "{text}");
        assert!(
            text.contains("[detector]\npalette = \"palette.json\""),
            "{text}"
        );
        // A second calibration replaces the entry instead of adding one.
        point_config_at(&config, Path::new("/elsewhere/p.json")).unwrap();
        let text = std::fs::read_to_string(&config).unwrap();
        assert_eq!(text.matches("palette =").count(), 1, "{text}");
        assert!(text.contains("\"/elsewhere/p.json\""), "{text}");
    }

    #[test]
    fn bad_labels_name_the_file_and_the_field() {
        let dir = tempfile::tempdir().unwrap();
        let labels = dir.path().join("labels.json");
        std::fs::write(
            &labels,
            r#"[{"image": "a.png", "leds": [{"x": 1, "y": 2}]}]"#,
        )
        .unwrap();
        let err = format!("{:#}", palette_from_labels(&labels).unwrap_err());
        assert!(
            err.contains("labels.json") && err.contains("colour"),
            "{err}"
        );
        std::fs::write(&labels, r#"[{"image": "missing.png", "leds": []}]"#).unwrap();
        let err = format!("{:#}", palette_from_labels(&labels).unwrap_err());
        assert!(err.contains("missing.png"), "{err}");
        std::fs::write(&labels, "[]").unwrap();
        let err = format!("{:#}", palette_from_labels(&labels).unwrap_err());
        assert!(err.contains("1 to"), "{err}");
    }
}
