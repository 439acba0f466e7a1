//! Binary words: vocabulary trees over bit-string descriptors (ORB/BRIEF-like, 256 bits), compared
//! by Hamming distance and trained by **k-majority** as DBoW2 does for ORB: k-means++ seeding with
//! the squared Hamming distance, assignment to the nearest centre by Hamming distance (ties to the
//! lower index), and each centre replaced by the per-bit majority of its members (a bit is set when
//! more than half of the members have it set; ties clear it).
//!
//! Bit order: bit `i` of a descriptor is bit `i % 8` (least significant first) of byte `i / 8`.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::tree::{self, Centre, Split, plus_plus};
use super::{
    Metric, VocabError, VocabParams, Vocabulary, assemble, check_count, check_range, invalid,
};

/// Hamming distance between two bit strings of equal length (bits that differ); a longer input is
/// compared over the common prefix.
pub fn hamming(a: &[u8], b: &[u8]) -> u32 {
    let (ca, cb) = (a.chunks_exact(8), b.chunks_exact(8));
    let tail: u32 = ca
        .remainder()
        .iter()
        .zip(cb.remainder())
        .map(|(x, y)| (x ^ y).count_ones())
        .sum();
    let word = |c: &[u8]| u64::from_le_bytes(c.try_into().unwrap_or([0; 8]));
    ca.zip(cb)
        .map(|(x, y)| (word(x) ^ word(y)).count_ones())
        .sum::<u32>()
        + tail
}

/// Index of the bit string nearest to `point` by Hamming distance (ties to the lowest index).
pub(super) fn nearest_bits<'c>(point: &[u8], centres: impl Iterator<Item = &'c [u8]>) -> usize {
    let mut best = (0, u32::MAX);
    for (i, c) in centres.enumerate() {
        let d = hamming(point, c);
        if d < best.1 {
            best = (i, d);
        }
    }
    best.0
}

/// Trains a binary vocabulary on `data.len() / bytes` descriptors of `bytes` bytes each, stored back
/// to back (`dim = 8 · bytes` bits). Deterministic for equal `params.seed`; the `id` is
/// `kmaj-{branching}x{depth}-{dim}b-{hash}`.
///
/// Errors: parameters out of range, `bytes` outside 1..=`MAX_DIM / 8`, a length that is not a
/// multiple of `bytes`, or too few descriptors; each names its field.
pub fn train_binary(
    data: &[u8],
    bytes: usize,
    params: &VocabParams,
) -> Result<Vocabulary, VocabError> {
    params.validate()?;
    check_range("dim", bytes * 8, 8, super::MAX_DIM)?;
    if !data.len().is_multiple_of(bytes) {
        return Err(invalid(
            "descriptors",
            format!("length {} is not a multiple of {bytes} bytes", data.len()),
        ));
    }
    let count = data.len() / bytes;
    check_count(count, params)?;
    let mut builder = Majority {
        data,
        bytes,
        params,
        rng: ChaCha8Rng::seed_from_u64(params.seed),
    };
    let nodes = tree::build(&mut builder, count as u32, params);
    Ok(assemble(bytes * 8, Metric::Hamming, params, nodes))
}

/// State of one k-majority training run.
struct Majority<'a> {
    data: &'a [u8],
    bytes: usize,
    params: &'a VocabParams,
    rng: ChaCha8Rng,
}

impl Majority<'_> {
    fn point(&self, i: u32) -> &[u8] {
        let start = i as usize * self.bytes;
        &self.data[start..start + self.bytes]
    }

    /// Per-bit majority of `members` (set when more than half have the bit set).
    fn majority(&self, members: &[u32]) -> Vec<u8> {
        let mut ones = vec![0u32; self.bytes * 8];
        for &m in members {
            for (byte, &v) in self.point(m).iter().enumerate() {
                for bit in 0..8 {
                    ones[byte * 8 + bit] += u32::from((v >> bit) & 1);
                }
            }
        }
        let half = members.len() as u32;
        let mut out = vec![0u8; self.bytes];
        for (i, &n) in ones.iter().enumerate() {
            if 2 * n > half {
                out[i / 8] |= 1 << (i % 8);
            }
        }
        out
    }

    fn assign(&self, members: &[u32], centres: &[Vec<u8>], assignment: &mut [usize]) -> bool {
        let mut changed = false;
        for (a, &m) in assignment.iter_mut().zip(members) {
            let nearest = nearest_bits(self.point(m), centres.iter().map(Vec::as_slice));
            changed |= *a != nearest;
            *a = nearest;
        }
        changed
    }

    fn groups(&self, members: &[u32], assignment: &[usize]) -> Vec<Vec<u32>> {
        let mut groups = vec![Vec::new(); self.params.branching];
        for (&a, &m) in assignment.iter().zip(members) {
            groups[a].push(m);
        }
        groups
    }
}

impl Split for Majority<'_> {
    fn centre(&self, members: &[u32]) -> Centre {
        let bits = self.majority(members);
        Centre {
            centroid: Vec::new(),
            bits,
        }
    }

    /// k-majority on `members`; every member is nearest (ties to the lower index) to its own
    /// returned cluster's centre.
    fn split(&mut self, members: &[u32]) -> Vec<(Centre, Vec<u32>)> {
        let (data, bytes) = (self.data, self.bytes);
        let point = |i: u32| &data[i as usize * bytes..(i as usize + 1) * bytes];
        let d2 = |a: u32, b: u32| f64::from(hamming(point(a), point(b))).powi(2);
        let seeds = plus_plus(&mut self.rng, members, self.params.branching, d2);
        let mut centres: Vec<Vec<u8>> = seeds.iter().map(|&m| point(m).to_vec()).collect();
        let mut assignment = vec![usize::MAX; members.len()];
        self.assign(members, &centres, &mut assignment);
        for _ in 0..self.params.iterations {
            let groups = self.groups(members, &assignment);
            for (centre, group) in centres.iter_mut().zip(&groups) {
                if !group.is_empty() {
                    *centre = self.majority(group);
                }
            }
            if !self.assign(members, &centres, &mut assignment) {
                break;
            }
        }
        let groups = self.groups(members, &assignment);
        centres
            .into_iter()
            .zip(groups)
            .filter(|(_, g)| !g.is_empty())
            .map(|(bits, g)| {
                let centroid = Vec::new();
                (Centre { centroid, bits }, g)
            })
            .collect()
    }
}

/// Serde of a node's bit string as lowercase hex (two digits per byte, the byte order of
/// [`hamming`]); an empty string is an empty bit string.
pub(super) mod hex_bits {
    use serde::{Deserialize, Deserializer, Serializer};

    /// Writes `bits` as hex.
    pub fn serialize<S: Serializer>(bits: &[u8], s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(&super::to_hex(bits))
    }

    /// Reads hex into bytes; odd lengths and non-hex digits are errors.
    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<u8>, D::Error> {
        let text = String::deserialize(d)?;
        super::parse_hex(&text).map_err(serde::de::Error::custom)
    }
}

/// Writes bytes as lowercase hex, two digits per byte (the form of binary descriptors and of a
/// `hamming` tree's centres in JSON).
pub fn to_hex(bytes: &[u8]) -> String {
    use std::fmt::Write;
    bytes
        .iter()
        .fold(String::with_capacity(2 * bytes.len()), |mut s, b| {
            let _ = write!(s, "{b:02x}");
            s
        })
}

/// Parses a hex string (upper or lower case, two digits per byte) into bytes.
pub fn parse_hex(text: &str) -> Result<Vec<u8>, String> {
    if !text.is_ascii() {
        return Err("not a hex string (non-ASCII characters)".into());
    }
    if !text.len().is_multiple_of(2) {
        return Err(format!("{} hex digits: a byte takes two", text.len()));
    }
    (0..text.len())
        .step_by(2)
        .map(|i| {
            text.get(i..i + 2)
                .and_then(|d| u8::from_str_radix(d, 16).ok())
                .ok_or_else(|| format!("`{}` at {i} is not a hex byte", &text[i..i + 2]))
        })
        .collect()
}
