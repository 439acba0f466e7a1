//! Colour signatures: the sorted multiset of a landmark's (or a cluster's) LED colours.

/// Most LEDs a landmark may have (bounds the per-landmark subset table and LED assignment search).
pub(crate) const MAX_LEDS_PER_LANDMARK: usize = 8;

/// A sorted multiset of palette colours, of at most [`MAX_LEDS_PER_LANDMARK`] entries. Copy, hashable,
/// no heap: a query builds one on the stack.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Signature {
    len: u8,
    colours: [u16; MAX_LEDS_PER_LANDMARK],
}

impl Signature {
    /// The signature of the given colours (any order); `None` if there are more than
    /// [`MAX_LEDS_PER_LANDMARK`].
    pub(crate) fn from_colours(colours: impl IntoIterator<Item = u16>) -> Option<Self> {
        let mut sig = Self {
            len: 0,
            colours: [0; MAX_LEDS_PER_LANDMARK],
        };
        for c in colours {
            let n = usize::from(sig.len);
            if n == MAX_LEDS_PER_LANDMARK {
                return None;
            }
            let at = sig.colours[..n].partition_point(|&x| x <= c);
            sig.colours.copy_within(at..n, at + 1);
            sig.colours[at] = c;
            sig.len += 1;
        }
        Some(sig)
    }

    /// The colours, sorted ascending.
    pub fn colours(&self) -> &[u16] {
        &self.colours[..usize::from(self.len)]
    }

    /// Number of colours (LEDs).
    pub fn len(&self) -> usize {
        usize::from(self.len)
    }

    /// True for the empty signature.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }
}
