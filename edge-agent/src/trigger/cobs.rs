//! Consistent Overhead Byte Stuffing (COBS), the framing layer of the trigger protocol.
//!
//! COBS rewrites a byte string so that it contains no `0x00`, at a cost of one byte per started
//! 254-byte run; `0x00` is then free to delimit frames on the wire (see `docs/trigger-protocol.md`).

use thiserror::Error;

/// Why a COBS-encoded byte string could not be decoded.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
pub enum CobsError {
    /// The encoded string held a `0x00` byte, which COBS never produces.
    #[error("COBS data contains a zero byte at offset {offset}")]
    ZeroByte {
        /// Offset of the zero byte in the encoded string.
        offset: usize,
    },
    /// A block code pointed past the end of the encoded string.
    #[error("COBS block at offset {offset} needs {needed} bytes but only {available} remain")]
    Truncated {
        /// Offset of the block code.
        offset: usize,
        /// Bytes the block code announces, code byte included.
        needed: usize,
        /// Bytes left from the block code to the end.
        available: usize,
    },
}

/// Appends the COBS encoding of `data` to `out` (no delimiter is written).
pub fn encode(data: &[u8], out: &mut Vec<u8>) {
    let mut code_index = out.len();
    out.push(0);
    let mut code: u8 = 1;
    for &byte in data {
        if byte == 0 {
            out[code_index] = code;
            code_index = out.len();
            out.push(0);
            code = 1;
            continue;
        }
        out.push(byte);
        code += 1;
        if code == 0xFF {
            out[code_index] = code;
            code_index = out.len();
            out.push(0);
            code = 1;
        }
    }
    out[code_index] = code;
}

/// Decodes one COBS-encoded string (the bytes between two delimiters).
pub fn decode(data: &[u8]) -> Result<Vec<u8>, CobsError> {
    let mut out = Vec::with_capacity(data.len());
    let mut index = 0;
    while index < data.len() {
        let code = data[index];
        if code == 0 {
            return Err(CobsError::ZeroByte { offset: index });
        }
        let end = index + usize::from(code);
        if end > data.len() {
            return Err(CobsError::Truncated {
                offset: index,
                needed: usize::from(code),
                available: data.len() - index,
            });
        }
        let block = &data[index + 1..end];
        if let Some(zero) = block.iter().position(|&b| b == 0) {
            return Err(CobsError::ZeroByte {
                offset: index + 1 + zero,
            });
        }
        out.extend_from_slice(block);
        index = end;
        if code != 0xFF && index < data.len() {
            out.push(0);
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::collection::vec;
    use proptest::prelude::*;

    fn encoded(data: &[u8]) -> Vec<u8> {
        let mut out = Vec::new();
        encode(data, &mut out);
        out
    }

    #[test]
    fn known_vectors_from_the_cobs_paper() {
        assert_eq!(encoded(&[]), [0x01]);
        assert_eq!(encoded(&[0x00]), [0x01, 0x01]);
        assert_eq!(encoded(&[0x00, 0x00]), [0x01, 0x01, 0x01]);
        assert_eq!(
            encoded(&[0x11, 0x22, 0x00, 0x33]),
            [0x03, 0x11, 0x22, 0x02, 0x33]
        );
        assert_eq!(
            encoded(&[0x11, 0x00, 0x00, 0x00]),
            [0x02, 0x11, 0x01, 0x01, 0x01]
        );
    }

    #[test]
    fn long_runs_round_trip_and_never_contain_zero() {
        for len in [253usize, 254, 255, 508, 600] {
            let data: Vec<u8> = (0..len).map(|i| (i % 255) as u8 + 1).collect();
            let enc = encoded(&data);
            assert!(!enc.contains(&0), "len {len}");
            assert_eq!(decode(&enc).unwrap(), data, "len {len}");
        }
        let mixed: Vec<u8> = (0..1000).map(|i| (i * 7 % 256) as u8).collect();
        assert_eq!(decode(&encoded(&mixed)).unwrap(), mixed);
    }

    #[test]
    fn rejects_zero_and_truncation() {
        assert_eq!(
            decode(&[0x03, 0x11, 0x00]),
            Err(CobsError::ZeroByte { offset: 2 })
        );
        assert_eq!(
            decode(&[0x05, 0x11, 0x22]),
            Err(CobsError::Truncated {
                offset: 0,
                needed: 5,
                available: 3
            })
        );
    }

    /// Fuzz: any byte string either decodes (then it held no zero, the output is no longer than
    /// the input and re-encodes to a string that decodes to it again) or is refused with an
    /// offset that points at the faulty byte inside it. 2000 cases, fixed seed.
    #[test]
    fn fuzz_arbitrary_bytes_decode_or_name_the_offset() {
        // Raw bytes, and bytes with few zeros and many short block codes, so that more strings
        // get past the first block.
        let byte = prop_oneof![
            6 => 1u8..=255,
            1 => Just(0u8),
            4 => 1u8..8,
            1 => Just(0xFFu8),
        ];
        let data = prop_oneof![vec(any::<u8>(), 0..600), vec(byte, 0..600)];
        crate::fuzzing::fuzz_runner(2000, 0xC0)
            .run(&data, |data| {
                match decode(&data) {
                    Ok(out) => {
                        prop_assert!(!data.contains(&0));
                        prop_assert!(out.len() <= data.len());
                        prop_assert_eq!(decode(&encoded(&out)), Ok(out.clone()));
                    }
                    Err(err) => {
                        prop_assert!(err.to_string().contains("offset"), "{}", err);
                        match err {
                            CobsError::ZeroByte { offset } => {
                                prop_assert!(offset < data.len());
                                prop_assert_eq!(data[offset], 0);
                            }
                            CobsError::Truncated {
                                offset,
                                needed,
                                available,
                            } => {
                                prop_assert!(offset < data.len());
                                prop_assert_eq!(usize::from(data[offset]), needed);
                                prop_assert_eq!(available, data.len() - offset);
                                prop_assert!(needed > available);
                            }
                        }
                    }
                }
                Ok(())
            })
            .unwrap();
    }

    /// Fuzz: every byte string round-trips, its encoding holds no zero and costs at most one
    /// byte per started 254-byte run. 2000 cases, fixed seed.
    #[test]
    fn fuzz_round_trip_of_arbitrary_data() {
        let data = prop_oneof![
            vec(any::<u8>(), 0..1200),
            vec(prop_oneof![Just(0u8), 1u8..=255], 0..1200),
            // Long zero-free runs: the 0xFF block code and its boundaries.
            vec(1u8..=255, 250..800),
        ];
        crate::fuzzing::fuzz_runner(2000, 0xC1)
            .run(&data, |data| {
                let enc = encoded(&data);
                prop_assert!(!enc.contains(&0));
                prop_assert!(enc.len() <= data.len() + data.len() / 254 + 1);
                prop_assert_eq!(decode(&enc), Ok(data));
                Ok(())
            })
            .unwrap();
    }
}
