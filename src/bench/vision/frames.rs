//! The frames `asterism bench vision` times: the optical-flow paper's laboratory route rendered at
//! 640×480 and at 1280×960 (the same lens with every intrinsic doubled), lit by the landmarks'
//! flashes, with the ceiling's tile grid for the optical flow.

use std::path::Path;

use asterism_edge::agent::calibrate_colours;
use asterism_edge::sim::camera::camera_model;
use asterism_edge::sim::scenario::Scenario;
use asterism_edge::sim::scenarios;
use asterism_edge::sim::world::{SimOptions, Simulation};
use asterism_edge::vision::{CameraModel, DetectorParams, Palette, Pipeline, PipelineParams};
use asterism_model::CameraMount;

/// One resolution's frames and what the kernels need to run on them.
pub struct FrameSet {
    /// Width and height, px.
    pub size: (usize, usize),
    /// Interleaved RGB frames, in order.
    pub rgb: Vec<Vec<u8>>,
    /// The camera model the robot believes in.
    pub model: CameraModel,
    /// The camera mounting.
    pub mounting: CameraMount,
    /// The palette learned for these frames.
    pub palette: Palette,
}

/// The laboratory route at `scale` × 640×480 (1 or 2).
pub fn scenario(scale: u32) -> anyhow::Result<Scenario> {
    let mut s = Scenario::parse(scenarios::VO_LAB, Path::new("."))?;
    let c = &mut s.camera;
    let k = f64::from(scale);
    c.width *= scale;
    c.height *= scale;
    c.fx *= k;
    c.fy *= k;
    // pixel centres: (w − 1)/2 at any size
    c.cx = (c.cx + 0.5) * k - 0.5;
    c.cy = (c.cy + 0.5) * k - 0.5;
    s.validate()?;
    Ok(s)
}

/// Renders `n` consecutive frames of the route, from `skip` frames after its start.
pub fn render(scale: u32, skip: usize, n: usize) -> anyhow::Result<FrameSet> {
    let s = scenario(scale)?;
    let mut sim = Simulation::from_scenario(
        &s,
        SimOptions {
            render: true,
            shared_ir: None,
        },
    )?;
    let mut rgb = Vec::with_capacity(n);
    for i in 0..skip + n {
        anyhow::ensure!(sim.step()?.is_some(), "the route ended after {i} frames");
        if i >= skip {
            rgb.push(sim.frame().data.clone());
        }
    }
    let believed = s.camera.believed();
    let m = &believed.mount;
    Ok(FrameSet {
        size: (s.camera.width as usize, s.camera.height as usize),
        rgb,
        model: camera_model(&believed)?,
        mounting: m.camera_mount(),
        palette: calibrate_colours(&s)?,
    })
}

impl FrameSet {
    /// The LED pipeline (frame → bearings) for these frames.
    pub fn pipeline(&self) -> anyhow::Result<Pipeline> {
        let detector = DetectorParams {
            palette: Some(self.palette.clone()),
            ..DetectorParams::default()
        };
        Ok(Pipeline::new(
            self.model.clone(),
            self.mounting,
            detector,
            PipelineParams::default(),
        )?)
    }

    /// Writes the frames as `frame000.png`, … into `dir`.
    pub fn save(&self, dir: &Path) -> anyhow::Result<()> {
        let (w, h) = self.size;
        for (i, f) in self.rgb.iter().enumerate() {
            let path = dir.join(format!("frame{i:03}.png"));
            image::save_buffer(&path, f, w as u32, h as u32, image::ExtendedColorType::Rgb8)
                .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
        }
        Ok(())
    }
}
