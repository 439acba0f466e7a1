//! `asterism-edge detect IMAGE… --calibration FILE --json`: the detections of
//! still images, for inspecting the pipeline and comparing it with other
//! tools. A file that cannot be read is reported by name and skipped.

use std::path::{Path, PathBuf};

use serde::Serialize;

use crate::vision::{CameraModel, DetectorParams, LedBearing, Pipeline, PipelineParams};
use asterism_model::CameraMount;

/// `asterism-edge detect`.
#[derive(Debug, clap::Args)]
pub struct DetectArgs {
    /// PNG or JPEG files.
    #[arg(required = true)]
    pub images: Vec<PathBuf>,
    /// Camera calibration (ROS camera_calibration or OpenCV YAML).
    #[arg(long)]
    pub calibration: PathBuf,
    /// Palette JSON from calibrate-colors (monochrome mode without it).
    #[arg(long)]
    pub palette: Option<PathBuf>,
    /// The camera's tilt on the robot.
    #[command(flatten)]
    pub tilt: super::TiltArgs,
    /// Smallest blob, pixels.
    #[arg(long, default_value_t = 3)]
    pub min_area_px: u32,
    /// Largest blob, pixels.
    #[arg(long, default_value_t = 2000)]
    pub max_area_px: u32,
    /// Brightness floor, 0–255.
    #[arg(long, default_value_t = 64)]
    pub floor: u8,
    /// Print JSON (the only format).
    #[arg(long)]
    pub json: bool,
}

/// Prints the reports of `args.images` as JSON; each image that failed is named on stderr, and
/// then the command fails.
pub fn run(args: DetectArgs) -> anyhow::Result<()> {
    let opts = DetectOptions {
        calibration: args.calibration,
        palette: args.palette,
        mounting: args.tilt.mount(),
        area_px: (args.min_area_px, args.max_area_px),
        floor: args.floor,
    };
    let reports = detect(&args.images, &opts)?;
    println!("{}", serde_json::to_string_pretty(&reports)?);
    for r in reports.iter().filter(|r| r.error.is_some()) {
        eprintln!("{}: {}", r.image, r.error.as_deref().unwrap_or_default());
    }
    let failed = reports.iter().filter(|r| r.error.is_some()).count();
    anyhow::ensure!(
        failed == 0,
        "{failed} of {} images could not be processed",
        reports.len()
    );
    Ok(())
}

/// What to detect with.
#[derive(Debug, Clone)]
pub struct DetectOptions {
    /// ROS/OpenCV calibration YAML.
    pub calibration: PathBuf,
    /// Palette JSON (from `calibrate-colors`); `None`: monochrome mode.
    pub palette: Option<PathBuf>,
    /// Camera mounting (offset, roll, pitch, yaw).
    pub mounting: CameraMount,
    /// Smallest and largest blob area, pixels.
    pub area_px: (u32, u32),
    /// Brightness floor (0–255).
    pub floor: u8,
}

/// One detected LED, as printed.
#[derive(Debug, Serialize)]
pub struct DetectedLed {
    /// Centroid, pixels (origin at the top-left pixel's centre, x right, y down).
    pub centroid_px: [f64; 2],
    /// Blob area, pixels.
    pub area_px: u32,
    /// Colour class name (null in monochrome mode).
    pub colour: Option<String>,
    /// Unit bearing in the robot base frame.
    pub bearing: [f64; 3],
    /// Bearing standard deviation, radians.
    pub sigma_rad: f64,
}

/// The detections of one image, or why it failed.
#[derive(Debug, Serialize)]
pub struct ImageReport {
    /// The file.
    pub image: String,
    /// Width and height, pixels.
    pub size_px: Option<[u32; 2]>,
    /// The LEDs found.
    pub leds: Vec<DetectedLed>,
    /// What went wrong, if anything.
    pub error: Option<String>,
}

/// Runs the pipeline over every image; one report per image.
pub fn detect(images: &[PathBuf], opts: &DetectOptions) -> anyhow::Result<Vec<ImageReport>> {
    let model = CameraModel::from_yaml_file(&opts.calibration)
        .map_err(|e| anyhow::anyhow!("calibration {}: {e}", opts.calibration.display()))?;
    let palette = super::load_palette(opts.palette.as_deref())?;
    let names: Vec<String> = palette
        .iter()
        .flat_map(|p| p.classes.iter().map(|c| c.name.clone()))
        .collect();
    let params = DetectorParams {
        palette,
        floor: opts.floor,
        min_area_px: opts.area_px.0,
        max_area_px: opts.area_px.1,
        ..DetectorParams::default()
    };
    let mut pipeline = Pipeline::new(model, opts.mounting, params, PipelineParams::default())?;
    Ok(images
        .iter()
        .map(|path| one(&mut pipeline, path, &names))
        .collect())
}

fn one(pipeline: &mut Pipeline, path: &Path, names: &[String]) -> ImageReport {
    let mut report = ImageReport {
        image: path.display().to_string(),
        size_px: None,
        leds: Vec::new(),
        error: None,
    };
    let img = match image::open(path) {
        Ok(img) => img,
        Err(e) => {
            report.error = Some(format!("cannot read the image: {e}"));
            return report;
        }
    };
    let mut bearings: Vec<LedBearing> = Vec::new();
    let colour_mode = !names.is_empty();
    let result = if colour_mode {
        let rgb = img.to_rgb8();
        report.size_px = Some([rgb.width(), rgb.height()]);
        pipeline.process(rgb.as_raw(), &mut bearings)
    } else {
        let gray = img.to_luma8();
        report.size_px = Some([gray.width(), gray.height()]);
        pipeline.process_gray(gray.as_raw(), &mut bearings)
    };
    if let Err(e) = result {
        report.error = Some(e.to_string());
        return report;
    }
    report.leds = bearings
        .iter()
        .map(|b| DetectedLed {
            centroid_px: [b.centroid_px.x, b.centroid_px.y],
            area_px: b.area_px,
            colour: b.colour.and_then(|c| names.get(usize::from(c)).cloned()),
            bearing: [b.bearing.x, b.bearing.y, b.bearing.z],
            sigma_rad: b.sigma_rad,
        })
        .collect();
    report
}

#[cfg(test)]
mod tests {
    use super::*;

    fn data(name: &str) -> PathBuf {
        PathBuf::from(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../shared/data/cycloid-ceiling"
        ))
        .join(name)
    }

    fn options() -> DetectOptions {
        DetectOptions {
            calibration: PathBuf::from(concat!(
                env!("CARGO_MANIFEST_DIR"),
                "/src/vision/camera/testdata/ros_misspelt_equidistant.yaml"
            )),
            palette: None,
            mounting: CameraMount {
                offset_m: nalgebra::Vector3::zeros(),
                roll_rad: (-22f64).to_radians(),
                pitch_rad: 0.0,
                yaw_rad: 0.0,
            },
            area_px: (150, 20_000),
            floor: 64,
        }
    }

    #[test]
    fn real_frames_give_lights_and_bad_files_are_named_and_skipped() {
        let dir = tempfile::tempdir().unwrap();
        let corrupt = dir.path().join("corrupt.png");
        let mut bytes = std::fs::read(data("frame001.png")).unwrap();
        bytes.truncate(bytes.len() / 3);
        std::fs::write(&corrupt, bytes).unwrap();
        let images = [
            data("frame000.png"),
            corrupt.clone(),
            dir.path().join("missing.png"),
            data("frame001.png"),
        ];
        let reports = detect(&images, &options()).unwrap();
        assert_eq!(reports.len(), 4);
        for i in [0, 3] {
            let r = &reports[i];
            assert!(r.error.is_none(), "{:?}", r.error);
            assert_eq!(r.size_px, Some([640, 480]));
            // The frame shows 8–13 whole light panels and a few slivers at the fisheye's rim.
            assert!((8..=20).contains(&r.leds.len()), "{} lights", r.leds.len());
            for led in &r.leds {
                let n = led.bearing.iter().map(|v| v * v).sum::<f64>().sqrt();
                assert!((n - 1.0).abs() < 1e-9 && led.colour.is_none());
            }
        }
        let (a, b) = (reports[0].leds.len(), reports[3].leds.len());
        assert!(
            a.abs_diff(b) <= 2,
            "consecutive frames see the same lights: {a} vs {b}"
        );
        for i in [1, 2] {
            let e = reports[i].error.as_deref().expect("refused");
            assert!(e.contains("cannot read the image"), "{e}");
            assert!(reports[i].image.ends_with(".png"));
        }
    }

    #[test]
    fn an_unreadable_calibration_names_the_file() {
        let opts = DetectOptions {
            calibration: PathBuf::from("/nowhere/camera.yaml"),
            ..options()
        };
        let err = detect(&[data("frame000.png")], &opts)
            .unwrap_err()
            .to_string();
        assert!(err.contains("/nowhere/camera.yaml"), "{err}");
    }
}
