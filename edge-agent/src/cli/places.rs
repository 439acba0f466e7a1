//! `asterism-edge places …`: visual words of images for place recognition — descriptors for
//! training a vocabulary, training samples recorded at a place, and recognition of images — against
//! the server's REST API (an admin API key records, a viewer key recognizes).
//!
//! Images are PNG or JPEG, read as RGB; each image's features become descriptors
//! (`vision::words`: binary keypoints by default, or the paper's salient windows) and, through the
//! vocabulary downloaded from the server, word counts. A vocabulary fixes the features: one trained
//! on binary descriptors quantizes binary keypoints, one trained on windows quantizes windows.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::Serialize;

use super::api::Api;
use crate::vision::words::{self, FeatureKind, Vocabulary, WordExtractor};

/// `asterism-edge places …`.
#[derive(Debug, clap::Args)]
pub struct PlacesArgs {
    /// What to do.
    #[command(subcommand)]
    pub command: PlacesCommand,
}

/// The `places` subcommands.
#[derive(Debug, clap::Subcommand)]
pub enum PlacesCommand {
    /// Print the descriptors of images as the body of `POST /v1/vocabularies`.
    Descriptors {
        /// Folder of PNG/JPEG frames.
        #[arg(long)]
        images: PathBuf,
        /// Id of the vocabulary to train.
        #[arg(long)]
        id: String,
        /// Features: `binary` (a few hundred oriented corners, 256-bit descriptors; the default)
        /// or `windows` (the paper's ~20 salient windows, 24 values each).
        #[arg(long, default_value = "binary")]
        features: FeatureKind,
    },
    /// Download a vocabulary from the server into a file (for `[places] vocabulary`).
    Vocabulary {
        /// The vocabulary's id.
        #[arg(long)]
        id: String,
        /// Where to write it.
        #[arg(long)]
        out: PathBuf,
        /// REST base URL.
        #[arg(long, default_value = "http://127.0.0.1:8080/v1")]
        api: String,
        /// API key (or ASTERISM_API_KEY).
        #[arg(long, env = "ASTERISM_API_KEY", hide_env_values = true)]
        api_key: String,
    },
    /// Record frames as training samples of a place: a folder of images, or the robot's own
    /// camera (from its edge.toml) while it drives around the place.
    Record {
        /// The place id.
        #[arg(long)]
        place: String,
        /// Folder of PNG/JPEG frames taken at the place.
        #[arg(long, required_unless_present = "config", conflicts_with = "config")]
        images: Option<PathBuf>,
        /// The robot's edge configuration: frames come from its camera.
        #[arg(long)]
        config: Option<PathBuf>,
        /// With --config: samples to record.
        #[arg(long, default_value_t = 60)]
        frames: usize,
        /// With --config: one sample every this many frames.
        #[arg(long, default_value_t = 10)]
        every: usize,
        /// The server, the map and the vocabulary.
        #[command(flatten)]
        api: ApiArgs,
    },
    /// Print each image's place scores.
    Recognize {
        /// PNG or JPEG files.
        #[arg(required = true)]
        images: Vec<PathBuf>,
        /// `leaf`, `hierarchical` or `l1`.
        #[arg(long, default_value = "leaf")]
        scoring: String,
        /// The server, the map and the vocabulary.
        #[command(flatten)]
        api: ApiArgs,
        /// Print JSON (the only format).
        #[arg(long)]
        json: bool,
    },
}

/// The server's REST API, the map and the vocabulary.
#[derive(Debug, clap::Args)]
pub struct ApiArgs {
    /// REST base URL.
    #[arg(long, default_value = "http://127.0.0.1:8080/v1")]
    pub api: String,
    /// API key (or ASTERISM_API_KEY): admin to record, viewer to recognize.
    #[arg(long, env = "ASTERISM_API_KEY", hide_env_values = true)]
    pub api_key: String,
    /// The map the places belong to.
    #[arg(long)]
    pub map: String,
    /// Vocabulary file, as downloaded from `GET /v1/vocabularies/{id}`.
    #[arg(long)]
    pub vocabulary: PathBuf,
}

impl ApiArgs {
    fn api(&self) -> Api {
        Api {
            url: self.api.clone(),
            key: self.api_key.clone(),
        }
    }
}

/// Runs one `places` subcommand and prints its answer (JSON).
pub async fn run(args: PlacesArgs) -> anyhow::Result<()> {
    let out = match args.command {
        PlacesCommand::Descriptors {
            images,
            id,
            features,
        } => descriptors(&images_in(&images)?, &id, features)?,
        PlacesCommand::Vocabulary {
            id,
            out,
            api,
            api_key,
        } => {
            let api = Api {
                url: api,
                key: api_key,
            };
            let v = fetch_vocabulary(&api, &id, &out).await?;
            serde_json::json!({ "id": v.id, "words": v.leaves().count(), "file": out.display().to_string() })
        }
        PlacesCommand::Record {
            place,
            images,
            config,
            frames,
            every,
            api,
        } => record_command(&place, images, config, frames, every, &api).await?,
        PlacesCommand::Recognize {
            images,
            scoring,
            api,
            json: _,
        } => {
            let vocab = load_vocabulary(&api.vocabulary)?;
            serde_json::to_value(recognize(&api.api(), &api.map, &vocab, &images, &scoring).await?)?
        }
    };
    println!("{}", serde_json::to_string_pretty(&out)?);
    Ok(())
}

/// `places record`: samples from a folder of images or from the robot's camera.
async fn record_command(
    place: &str,
    images: Option<PathBuf>,
    config: Option<PathBuf>,
    frames: usize,
    every: usize,
    api: &ApiArgs,
) -> anyhow::Result<serde_json::Value> {
    anyhow::ensure!(
        (1..=10_000).contains(&frames),
        "--frames must be in 1..=10000"
    );
    let vocab = load_vocabulary(&api.vocabulary)?;
    match (images, config) {
        (Some(dir), _) => {
            let images = images_in(&dir)?;
            record(&api.api(), &api.map, place, &vocab, &images).await
        }
        (None, Some(c)) => {
            let config = crate::config::EdgeConfig::load(&c)?;
            let samples = camera_word_counts(&config, &vocab, frames, every)?;
            record_counts(&api.api(), &api.map, place, &vocab, &samples).await
        }
        (None, None) => anyhow::bail!("places record needs --images or --config"),
    }
}

/// The images of `dir` (PNG/JPEG), sorted by name.
pub fn images_in(dir: &Path) -> anyhow::Result<Vec<PathBuf>> {
    let mut out: Vec<PathBuf> = std::fs::read_dir(dir)
        .map_err(|e| anyhow::anyhow!("--images {}: {e}", dir.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.extension()
                .and_then(|e| e.to_str())
                .is_some_and(|e| matches!(e.to_ascii_lowercase().as_str(), "png" | "jpg" | "jpeg"))
        })
        .collect();
    out.sort();
    anyhow::ensure!(
        !out.is_empty(),
        "--images {}: no PNG or JPEG files",
        dir.display()
    );
    Ok(out)
}

/// Extracts the features of one image with an extractor of `kind` for its size (reused while the
/// images keep one size).
fn extract<'e>(
    path: &Path,
    kind: FeatureKind,
    extractor: &'e mut Option<WordExtractor>,
) -> anyhow::Result<&'e WordExtractor> {
    let img = image::open(path)
        .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?
        .to_rgb8();
    let (w, h) = (img.width() as usize, img.height() as usize);
    if extractor.as_ref().is_none_or(|x| x.size() != (w, h)) {
        let fresh = WordExtractor::new(kind, w, h)
            .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
        *extractor = Some(fresh);
    }
    let ex = extractor.as_mut().expect("set above");
    ex.extract(img.as_raw())
        .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
    Ok(ex)
}

/// Every descriptor of `images` with the features of `kind`, as the body of
/// `POST /v1/vocabularies` with `id`.
pub fn descriptors(
    images: &[PathBuf],
    id: &str,
    kind: FeatureKind,
) -> anyhow::Result<serde_json::Value> {
    let mut extractor = None;
    let mut all = Vec::new();
    for p in images {
        all.extend(extract(p, kind, &mut extractor)?.descriptors());
    }
    anyhow::ensure!(!all.is_empty(), "no features in {} images", images.len());
    Ok(serde_json::json!({ "id": id, "descriptors": all }))
}

/// Word counts of each image in `vocab`, with the features it was trained for.
pub fn word_counts(
    images: &[PathBuf],
    vocab: &Vocabulary,
) -> anyhow::Result<Vec<BTreeMap<u32, u32>>> {
    let kind = FeatureKind::of(vocab);
    let mut extractor = None;
    images
        .iter()
        .map(|p| Ok(extract(p, kind, &mut extractor)?.counts(vocab)))
        .collect()
}

/// Reads a vocabulary file (as downloaded from `GET /v1/vocabularies/{id}`).
pub fn load_vocabulary(path: &Path) -> anyhow::Result<Vocabulary> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| anyhow::anyhow!("--vocabulary {}: {e}", path.display()))?;
    words::load_vocabulary(&text)
        .map_err(|e| anyhow::anyhow!("--vocabulary {}: {e}", path.display()))
}

/// Downloads vocabulary `id` from the server, checks it, and writes it to `out` atomically.
pub async fn fetch_vocabulary(api: &Api, id: &str, out: &Path) -> anyhow::Result<Vocabulary> {
    let path = format!("/vocabularies/{id}");
    let (status, text) = api.get(&path).await?;
    anyhow::ensure!(
        status.is_success(),
        "GET {}: {status}: {text}",
        api.endpoint(&path)
    );
    let vocab =
        words::load_vocabulary(&text).map_err(|e| anyhow::anyhow!("vocabulary `{id}`: {e}"))?;
    let tmp = out.with_extension("json.tmp");
    std::fs::write(&tmp, &text).map_err(|e| anyhow::anyhow!("{}: {e}", tmp.display()))?;
    std::fs::rename(&tmp, out).map_err(|e| anyhow::anyhow!("{}: {e}", out.display()))?;
    Ok(vocab)
}

/// `POST path`; a status other than success is an error with the server's answer.
async fn post(
    api: &Api,
    path: &str,
    body: &serde_json::Value,
) -> anyhow::Result<serde_json::Value> {
    let (status, value) = api.post(path, body).await?;
    anyhow::ensure!(status.is_success(), "POST {path}: {status}: {value}");
    Ok(value)
}

/// Records each image as a training sample of `place` of `map`; returns the server's answer.
pub async fn record(
    api: &Api,
    map: &str,
    place: &str,
    vocab: &Vocabulary,
    images: &[PathBuf],
) -> anyhow::Result<serde_json::Value> {
    let samples: Vec<BTreeMap<u32, u32>> = word_counts(images, vocab)?
        .into_iter()
        .filter(|c| !c.is_empty())
        .collect();
    anyhow::ensure!(!samples.is_empty(), "no image had a feature with a word");
    let body = serde_json::json!({ "vocabulary_id": vocab.id, "samples": samples });
    post(api, &format!("/maps/{map}/places/{place}/samples"), &body).await
}

/// Word counts of up to `frames` frames from the robot's configured camera (`edge.toml`), one
/// every `every` frames, while the robot drives around the place (RGB cameras).
pub fn camera_word_counts(
    config: &crate::config::EdgeConfig,
    vocab: &Vocabulary,
    frames: usize,
    every: usize,
) -> anyhow::Result<Vec<BTreeMap<u32, u32>>> {
    anyhow::ensure!(
        config.camera.format == "rgb",
        "places record: camera.format must be `rgb`"
    );
    let mut camera = super::camera::camera(config, crate::camera::PixelFormat::Rgb8)?;
    let mut extractor: Option<WordExtractor> = None;
    let (mut out, mut seen) = (Vec::new(), 0usize);
    while out.len() < frames {
        let frame = match camera.capture() {
            Ok(Some(f)) => f,
            Ok(None) => break,
            Err(e) => {
                tracing::warn!(error = %e, "frame skipped");
                continue;
            }
        };
        seen += 1;
        if !(seen - 1).is_multiple_of(every.max(1)) {
            continue;
        }
        let ex = match &mut extractor {
            Some(x) => x,
            None => extractor.insert(WordExtractor::for_vocabulary(
                vocab,
                frame.width as usize,
                frame.height as usize,
            )?),
        };
        let counts = ex.word_counts(&frame.data, vocab)?;
        if !counts.is_empty() {
            out.push(counts);
        }
    }
    anyhow::ensure!(
        !out.is_empty(),
        "places record: the camera gave no frame with words"
    );
    Ok(out)
}

/// Records `samples` (word counts) as training samples of `place` of `map`.
pub async fn record_counts(
    api: &Api,
    map: &str,
    place: &str,
    vocab: &Vocabulary,
    samples: &[BTreeMap<u32, u32>],
) -> anyhow::Result<serde_json::Value> {
    let body = serde_json::json!({ "vocabulary_id": vocab.id, "samples": samples });
    post(api, &format!("/maps/{map}/places/{place}/samples"), &body).await
}

/// The recognition of one image.
#[derive(Debug, Serialize)]
pub struct ImageRecognition {
    /// The file.
    pub image: String,
    /// Distinct words in it.
    pub words: usize,
    /// The server's answer (place, name, score, runner-up, unknown, every place's score).
    pub result: serde_json::Value,
}

/// Recognizes each image against the places of `map`.
pub async fn recognize(
    api: &Api,
    map: &str,
    vocab: &Vocabulary,
    images: &[PathBuf],
    scoring: &str,
) -> anyhow::Result<Vec<ImageRecognition>> {
    let counts = word_counts(images, vocab)?;
    let mut out = Vec::with_capacity(images.len());
    for (path, c) in images.iter().zip(counts) {
        let body =
            serde_json::json!({ "vocabulary_id": vocab.id, "counts": c, "scoring": scoring });
        out.push(ImageRecognition {
            image: path.display().to_string(),
            words: c.len(),
            result: post(api, &format!("/maps/{map}/places/recognize"), &body).await?,
        });
    }
    Ok(out)
}
