//! Run-based connected-component labelling (union-find over horizontal runs of foreground pixels).
//!
//! A run is a maximal horizontal stretch of foreground pixels in one row. Runs of consecutive rows
//! that touch are merged with union-find; the root of a component is always its first run in raster
//! order (union links the larger index to the smaller), so one final in-order pass flattens every
//! run onto its root. All storage is allocated once for the worst case (⌈w/2⌉ runs a row).

use super::source::Source;

/// Which neighbours join two foreground pixels into one blob.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
pub enum Connectivity {
    /// Edge neighbours only (left, right, up, down).
    Four,
    /// Edge and corner neighbours (the default: a thin diagonal LED streak stays one blob).
    #[default]
    Eight,
}

/// One run: pixels `x0..x1` (exclusive) of row `y`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub(super) struct Run {
    pub x0: u16,
    pub x1: u16,
    pub y: u16,
}

/// Labeller state, reused from frame to frame.
pub(super) struct Labeller {
    width: usize,
    height: usize,
    slack: u32,
    pub runs: Vec<Run>,
    /// Union-find parent of each run; after [`Labeller::resolve`] the root of each run.
    pub parent: Vec<u32>,
    /// Pixel count of each root run's component (valid for roots after `resolve`).
    pub area: Vec<u32>,
    row: Vec<u8>,
}

impl Labeller {
    /// Allocates for a `width × height` frame (width ≤ 65535, height ≤ 65535; checked by the caller).
    pub fn new(width: usize, height: usize, connectivity: Connectivity) -> Self {
        let capacity = width.div_ceil(2) * height;
        Self {
            width,
            height,
            slack: match connectivity {
                Connectivity::Four => 0,
                Connectivity::Eight => 1,
            },
            runs: Vec::with_capacity(capacity),
            parent: Vec::with_capacity(capacity),
            area: Vec::with_capacity(capacity),
            row: vec![0; width],
        }
    }

    /// Labels the pixels of `src` whose brightness is ≥ `floor` and for which `keep(x, y)` holds.
    pub fn label<S: Source>(&mut self, src: &S, floor: u8, keep: impl Fn(usize, usize) -> bool) {
        self.runs.clear();
        self.parent.clear();
        let mut prev = 0..0;
        for y in 0..self.height {
            let start = self.runs.len();
            if src.row_brightness(y, floor, &mut self.row) {
                self.extract_runs(y, floor, &keep);
            }
            let cur = start..self.runs.len();
            self.connect(prev, cur.clone());
            prev = cur;
        }
        self.resolve();
    }

    fn extract_runs(&mut self, y: usize, floor: u8, keep: &impl Fn(usize, usize) -> bool) {
        let mut x = 0;
        let w = self.width;
        while x < w {
            if self.row[x] < floor || !keep(x, y) {
                x += 1;
                continue;
            }
            let x0 = x;
            while x < w && self.row[x] >= floor && keep(x, y) {
                x += 1;
            }
            let id = self.runs.len() as u32;
            self.runs.push(Run {
                x0: x0 as u16,
                x1: x as u16,
                y: y as u16,
            });
            self.parent.push(id);
        }
    }

    /// Unions each run of the current row with the touching runs of the previous row.
    fn connect(&mut self, prev: std::ops::Range<usize>, cur: std::ops::Range<usize>) {
        let s = self.slack;
        let mut j = prev.start;
        for a in cur {
            let (a0, a1) = (u32::from(self.runs[a].x0), u32::from(self.runs[a].x1));
            while j < prev.end && u32::from(self.runs[j].x1) + s <= a0 {
                j += 1;
            }
            let mut k = j;
            while k < prev.end && u32::from(self.runs[k].x0) < a1 + s {
                self.union(a as u32, k as u32);
                k += 1;
            }
        }
    }

    fn find(&mut self, mut i: u32) -> u32 {
        while self.parent[i as usize] != i {
            // Path halving.
            let grand = self.parent[self.parent[i as usize] as usize];
            self.parent[i as usize] = grand;
            i = grand;
        }
        i
    }

    fn union(&mut self, a: u32, b: u32) {
        let (ra, rb) = (self.find(a), self.find(b));
        if ra != rb {
            let (lo, hi) = if ra < rb { (ra, rb) } else { (rb, ra) };
            self.parent[hi as usize] = lo;
        }
    }

    /// Points every run at its root and sums component areas into the roots.
    fn resolve(&mut self) {
        self.area.clear();
        self.area.resize(self.runs.len(), 0);
        for i in 0..self.runs.len() {
            // parent[i] ≤ i and every earlier run already points at its root.
            let root = self.parent[self.parent[i] as usize];
            self.parent[i] = root;
            let run = self.runs[i];
            self.area[root as usize] += u32::from(run.x1 - run.x0);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::super::source::Gray;
    use super::*;

    /// Labels a hand-drawn gray image (`#` = 255, `.` = 0) and returns, per component in raster
    /// order of its first run, its area.
    fn areas(art: &[&str], conn: Connectivity) -> Vec<u32> {
        let w = art[0].len();
        let data: Vec<u8> = art
            .iter()
            .flat_map(|r| r.bytes().map(|c| if c == b'#' { 255 } else { 0 }))
            .collect();
        let mut l = Labeller::new(w, art.len(), conn);
        l.label(
            &Gray {
                data: &data,
                width: w,
            },
            128,
            |_, _| true,
        );
        (0..l.runs.len())
            .filter(|&i| l.parent[i] as usize == i)
            .map(|i| l.area[i])
            .collect()
    }

    const ART: [&str; 6] = [
        "##..#.....",
        "#...#..##.",
        "....#.#...",
        ".#.....#..",
        "#.#####.#.",
        "........##",
    ];

    #[test]
    fn eight_connectivity_joins_diagonals() {
        // {(0,0),(1,0),(0,1)} = 3; column 4, rows 0–2 = 3; everything else joins through corners:
        // (7,1),(8,1),(6,2),(7,3),(8,4),(8,5),(9,5) and (6,4)…(2,4),(1,3),(0,4) = 14.
        assert_eq!(areas(&ART, Connectivity::Eight), vec![3, 3, 14]);
    }

    #[test]
    fn four_connectivity_splits_diagonals() {
        assert_eq!(
            areas(&ART, Connectivity::Four),
            vec![3, 3, 2, 1, 1, 1, 1, 5, 3]
        );
    }

    #[test]
    fn u_shape_merges_into_one_root() {
        let art = ["#...#", "#...#", "#####"];
        assert_eq!(areas(&art, Connectivity::Four), vec![9]);
        let empty = [".....", "....."];
        assert!(areas(&empty, Connectivity::Eight).is_empty());
    }
}
