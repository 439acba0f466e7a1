//! LED landmark detection, the SCL paper's "cluster detection" and "cluster filter" (§3.2): the
//! [`LedDetector`] kernel (foreground, connected components with 4- or 8-[`Connectivity`], the size
//! filter, sub-pixel centroids and colours), the colour [`Palette`] and its learning from
//! frames of known landmarks ([`learn_palette`]), and the [`Pipeline`] from a frame to unit
//! bearings in the robot's base frame.

pub mod detector;
mod labeller;
pub mod palette;
mod palette_learn;
pub mod pipeline;
mod source;

pub use detector::{Blob, Connectivity, DetectorParams, LedDetector};
pub use palette::{ColourClass, Palette, PaletteError};
pub use palette_learn::{LabelledFrame, LabelledLed, PaletteParams, learn_palette};
pub use pipeline::{LedBearing, Pipeline, PipelineParams};
