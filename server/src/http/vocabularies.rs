//! Vocabulary routes: train a vocabulary of visual words (a hierarchical k-means tree) from uploaded
//! descriptors, import one, list, download (what the edge quantizes with) and delete.

use axum::Json;
use axum::extract::{Path, State};
use axum::http::StatusCode;
use serde::{Deserialize, Serialize};
use utoipa::ToSchema;
use utoipa_axum::router::OpenApiRouter;
use utoipa_axum::routes;

use super::{ApiJson, AppState};
use crate::error::{ApiError, ErrorBody};
use crate::store::StoreError;
use asterism_model::map;
use asterism_model::vocab::{Metric, VocabParams, Vocabulary, parse_hex, train, train_binary};

/// Most descriptors in one training upload.
pub const MAX_DESCRIPTORS: usize = 200_000;
/// Longest real-valued descriptor (components).
pub const MAX_DIM: usize = 256;
/// Longest binary descriptor (bits; 64 bytes, 128 hex digits).
pub const MAX_BITS: usize = 512;

pub(super) fn routes() -> OpenApiRouter<AppState> {
    OpenApiRouter::new()
        .routes(routes!(list, create))
        .routes(routes!(download, import, remove))
}

/// The vocabularies, for `GET /vocabularies`.
#[derive(Serialize, ToSchema)]
struct VocabularyList {
    vocabularies: Vec<VocabularyEntry>,
}

/// One stored vocabulary.
#[derive(Serialize, ToSchema)]
struct VocabularyEntry {
    /// Vocabulary id.
    id: String,
    /// When it was stored, UNIX-epoch nanoseconds.
    created_ns: i64,
}

/// A vocabulary's shape, answered when one is trained or imported.
#[derive(Serialize, ToSchema)]
struct VocabularySummary {
    /// Vocabulary id.
    id: String,
    /// Descriptor dimension.
    dim: usize,
    /// Children per inner node.
    branching: usize,
    /// Levels below the root.
    depth: usize,
    /// How descriptors are compared: `l2` (real-valued) or `hamming` (binary).
    metric: Metric,
    /// Nodes in the tree (the root included).
    nodes: usize,
    /// Leaves: the words the edge sends.
    leaves: usize,
}

/// `POST /vocabularies`: train from descriptors.
#[derive(Debug, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
struct TrainBody {
    /// Vocabulary id.
    id: String,
    /// One descriptor per feature, all of one kind and length: arrays of numbers (the edge's
    /// attention windows, trained by k-means into an `l2` tree) or lowercase hex strings of bit
    /// strings (the edge's binary keypoints, 64 hex digits for 256 bits, trained by k-majority
    /// into a `hamming` tree).
    #[schema(min_items = 1, max_items = 200_000)]
    descriptors: Vec<Descriptor>,
    /// Children per node (default 8).
    #[serde(default)]
    branching: Option<usize>,
    /// Levels below the root (default 3).
    #[serde(default)]
    depth: Option<usize>,
    /// Seed of the k-means++ seeding (default 0), so training is repeatable.
    #[serde(default)]
    seed: Option<u64>,
}

/// One training descriptor: real-valued components or a hex bit string.
// `Serialize` only so that `#[serde(untagged)]` is an attribute utoipa reads (a `oneOf`
// schema); the body is read by the hand-written `Deserialize` below.
#[derive(Debug, Serialize, ToSchema)]
#[serde(untagged)]
enum Descriptor {
    /// Real-valued components.
    Real(Vec<f32>),
    /// A bit string as hex, two digits per byte (bit `i` is bit `i % 8` of byte `i / 8`).
    Bits(String),
}

impl<'de> Deserialize<'de> for Descriptor {
    /// An array of numbers or a string; a bad component is reported at its own index
    /// (`descriptors[3][7]`).
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct Visit;
        impl<'de> serde::de::Visitor<'de> for Visit {
            type Value = Descriptor;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("an array of numbers or a hex string")
            }
            fn visit_str<E: serde::de::Error>(self, v: &str) -> Result<Descriptor, E> {
                Ok(Descriptor::Bits(v.to_owned()))
            }
            fn visit_seq<A: serde::de::SeqAccess<'de>>(
                self,
                mut seq: A,
            ) -> Result<Descriptor, A::Error> {
                let mut out = Vec::with_capacity(seq.size_hint().unwrap_or(0).min(MAX_DIM));
                while let Some(x) = seq.next_element::<f32>()? {
                    out.push(x);
                }
                Ok(Descriptor::Real(out))
            }
        }
        d.deserialize_any(Visit)
    }
}

/// The uploaded descriptors, checked: all real of one length (flattened), or all binary of one
/// length (bytes, flattened); errors name `descriptors[i]`.
enum Training {
    Real(Vec<Vec<f32>>),
    Bits { bytes: usize, data: Vec<u8> },
}

fn check_descriptors(rows: Vec<Descriptor>) -> Result<Training, ApiError> {
    if rows.is_empty() || rows.len() > MAX_DESCRIPTORS {
        return Err(ApiError::field(
            "descriptors",
            format!("needs 1 to {MAX_DESCRIPTORS} descriptors"),
        ));
    }
    let kind_error = |i: usize| {
        ApiError::field(
            format!("descriptors[{i}]"),
            "every descriptor must be of the first one's kind (numbers or a hex string)",
        )
    };
    match &rows[0] {
        Descriptor::Real(first) => {
            if first.is_empty() || first.len() > MAX_DIM {
                return Err(ApiError::field(
                    "descriptors[0]",
                    format!("needs 1 to {MAX_DIM} values"),
                ));
            }
            let real = rows.into_iter().enumerate().map(|(i, r)| match r {
                Descriptor::Real(v) => Ok(v),
                Descriptor::Bits(_) => Err(kind_error(i)),
            });
            Ok(Training::Real(real.collect::<Result<_, _>>()?))
        }
        Descriptor::Bits(first) => {
            let bytes = first.len() / 2;
            if bytes == 0 || bytes * 8 > MAX_BITS {
                let rule = format!("needs 2 to {} hex digits", MAX_BITS / 4);
                return Err(ApiError::field("descriptors[0]", rule));
            }
            let mut data = Vec::with_capacity(bytes * rows.len());
            for (i, r) in rows.into_iter().enumerate() {
                let Descriptor::Bits(hex) = r else {
                    return Err(kind_error(i));
                };
                let field = format!("descriptors[{i}]");
                let bits = parse_hex(&hex).map_err(|e| ApiError::field(field.clone(), e))?;
                if bits.len() != bytes {
                    let rule = format!("has {} bytes, the first has {bytes}", bits.len());
                    return Err(ApiError::field(field, rule));
                }
                data.extend_from_slice(&bits);
            }
            Ok(Training::Bits { bytes, data })
        }
    }
}

/// Loads vocabulary `id`; the error names `field` when it does not exist.
pub(super) async fn load(state: &AppState, id: &str, field: &str) -> Result<Vocabulary, ApiError> {
    let doc = state
        .store
        .vocabulary(id)
        .await?
        .ok_or_else(|| ApiError::field(field, format!("vocabulary `{id}` does not exist")))?;
    serde_json::from_str(&doc)
        .map_err(|e| ApiError::Internal(anyhow::anyhow!("stored vocabulary `{id}`: {e}")))
}

/// Lists the stored vocabularies.
#[utoipa::path(get, path = "/vocabularies", tag = "vocabularies", operation_id = "list_vocabularies",
    responses((status = 200, description = "The vocabularies", body = VocabularyList)))]
async fn list(State(state): State<AppState>) -> Result<Json<VocabularyList>, ApiError> {
    let vocabularies = state
        .store
        .list_vocabularies()
        .await?
        .into_iter()
        .map(|(id, created_ns)| VocabularyEntry { id, created_ns })
        .collect();
    Ok(Json(VocabularyList { vocabularies }))
}

/// Downloads a vocabulary tree: what the edge quantizes its descriptors with.
#[utoipa::path(get, path = "/vocabularies/{id}", tag = "vocabularies", operation_id = "get_vocabulary",
    params(("id" = String, Path, description = "Vocabulary id")),
    responses((status = 200, description = "The vocabulary tree", body = Vocabulary)))]
async fn download(
    State(state): State<AppState>,
    Path(id): Path<String>,
) -> Result<Json<Vocabulary>, ApiError> {
    let doc = state
        .store
        .vocabulary(&id)
        .await?
        .ok_or_else(|| ApiError::not_found("vocabulary", &id))?;
    let v = serde_json::from_str(&doc)
        .map_err(|e| ApiError::Internal(anyhow::anyhow!("stored vocabulary `{id}`: {e}")))?;
    Ok(Json(v))
}

async fn store(state: &AppState, v: &Vocabulary) -> Result<(), ApiError> {
    let doc = serde_json::to_string(v).map_err(|e| ApiError::Internal(anyhow::anyhow!("{e}")))?;
    match state
        .store
        .insert_vocabulary(&v.id, &doc, crate::store::now_ns())
        .await
    {
        Err(StoreError::Exists) => {
            return Err(ApiError::Conflict(format!(
                "vocabulary `{}` exists; DELETE it first (its samples go with it)",
                v.id
            )));
        }
        other => other.map_err(super::maps::store_error)?,
    }
    // Lookups that found no such vocabulary are remembered: forget them.
    state.places.invalidate_all();
    Ok(())
}

fn summary(v: &Vocabulary) -> VocabularySummary {
    VocabularySummary {
        id: v.id.clone(),
        dim: v.dim,
        branching: v.branching,
        depth: v.depth,
        metric: v.metric,
        nodes: v.nodes.len(),
        leaves: v.leaves().count(),
    }
}

/// Trains a vocabulary (a hierarchical k-means tree; k-majority for binary descriptors) from
/// uploaded descriptors.
#[utoipa::path(post, path = "/vocabularies", tag = "vocabularies", operation_id = "train_vocabulary",
    request_body = TrainBody,
    responses(
        (status = 201, description = "Trained and stored", body = VocabularySummary),
        (status = 409, description = "A vocabulary with this id exists", body = ErrorBody),
    ))]
async fn create(
    State(state): State<AppState>,
    ApiJson(body): ApiJson<TrainBody>,
) -> Result<(StatusCode, Json<VocabularySummary>), ApiError> {
    map::check_id("id", &body.id).map_err(|e| ApiError::Validation(vec![e]))?;
    let body_id = body.id.clone();
    let defaults = VocabParams::default();
    let params = VocabParams {
        branching: body.branching.unwrap_or(defaults.branching),
        depth: body.depth.unwrap_or(defaults.depth),
        seed: body.seed.unwrap_or(defaults.seed),
        ..defaults
    };
    // k-means is CPU work: off the async threads.
    let training = check_descriptors(body.descriptors)?;
    let trained = tokio::task::spawn_blocking(move || match training {
        Training::Real(rows) => train(&rows, &params),
        Training::Bits { bytes, data } => train_binary(&data, bytes, &params),
    })
    .await
    .map_err(|e| ApiError::Internal(anyhow::anyhow!("{e}")))?
    .map_err(|e| ApiError::field(e.field(), e.to_string()))?;
    let trained = Vocabulary {
        id: body_id,
        ..trained
    };
    store(&state, &trained).await?;
    tracing::info!(vocabulary = %trained.id, nodes = trained.nodes.len(), "vocabulary trained");
    Ok((StatusCode::CREATED, Json(summary(&trained))))
}

/// Imports a vocabulary tree trained elsewhere.
#[utoipa::path(put, path = "/vocabularies/{id}", tag = "vocabularies", operation_id = "import_vocabulary",
    params(("id" = String, Path, description = "Vocabulary id; must equal the document's `id`")),
    request_body = Vocabulary,
    responses(
        (status = 201, description = "Imported", body = VocabularySummary),
        (status = 409, description = "A vocabulary with this id exists", body = ErrorBody),
    ))]
async fn import(
    State(state): State<AppState>,
    Path(id): Path<String>,
    ApiJson(v): ApiJson<Vocabulary>,
) -> Result<(StatusCode, Json<VocabularySummary>), ApiError> {
    if v.id != id {
        return Err(ApiError::field(
            "id",
            format!("must equal the vocabulary id in the path (`{id}`)"),
        ));
    }
    map::check_id("id", &v.id).map_err(|e| ApiError::Validation(vec![e]))?;
    v.validate()
        .map_err(|e| ApiError::field(e.field(), e.to_string()))?;
    store(&state, &v).await?;
    Ok((StatusCode::CREATED, Json(summary(&v))))
}

/// Deletes a vocabulary and the place samples recorded with it.
#[utoipa::path(delete, path = "/vocabularies/{id}", tag = "vocabularies", operation_id = "delete_vocabulary",
    params(("id" = String, Path, description = "Vocabulary id")),
    responses((status = 204, description = "Deleted")))]
async fn remove(
    State(state): State<AppState>,
    Path(id): Path<String>,
) -> Result<StatusCode, ApiError> {
    match state.store.delete_vocabulary(&id).await {
        Err(StoreError::NotFound) => return Err(ApiError::not_found("vocabulary", &id)),
        other => other.map_err(super::maps::store_error)?,
    }
    state.places.invalidate_all();
    Ok(StatusCode::NO_CONTENT)
}
