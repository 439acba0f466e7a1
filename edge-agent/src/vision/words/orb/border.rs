//! The black border around a fisheye's image circle, found in each frame so that the circle's rim
//! does not give corners (the rim is fixed in the image: its corners would be the same words in
//! every place, and they take the frame's corner quota).
//!
//! A frame has a border when at least three of its four corner pixels are dark (a fisheye's image
//! circle inside the frame leaves the frame's corners black; a room rarely darkens three corners at
//! once). The border is then every dark pixel connected (4-neighbours) to a dark frame corner, and a
//! pixel is kept for corner search only when it is more than [`RIM_GAP_PX`] (chessboard distance)
//! from the border. "Dark" is the edge's dark-luma limit ([`DARK_LUMA`], ≈ 15 DN) on the 5-tap
//! smoothed frame, so JPEG ringing in the black does not break the region up.

use crate::vision::words::DARK_LUMA;

/// Least chessboard distance (px of the level searched) between a kept corner and the border: the
/// Harris 7 × 7 window's half-side (3) plus the reach of the level's blur (2: the 5-tap binomial
/// at level 0, `pyrDown`'s 5-tap kernel above), so that no kept corner's window sees the rim.
pub const RIM_GAP_PX: usize = 5;

/// Finds the border of `smoothed` (`width × height`, 8-bit) into `border` (same size; 1 = border).
/// Returns the number of border pixels (0, `border` all zeros, when the frame has none). `queue`
/// is scratch.
pub fn find_border(
    smoothed: &[u8],
    width: usize,
    height: usize,
    border: &mut [u8],
    queue: &mut Vec<usize>,
) -> usize {
    let dark = (DARK_LUMA * 255.0).round() as u8;
    border.fill(0);
    queue.clear();
    let corners = [0, width - 1, (height - 1) * width, height * width - 1];
    if corners.iter().filter(|&&i| smoothed[i] < dark).count() < 3 {
        return 0;
    }
    for i in corners {
        if smoothed[i] < dark && border[i] == 0 {
            border[i] = 1;
            queue.push(i);
        }
    }
    let mut head = 0;
    while head < queue.len() {
        let i = queue[head];
        head += 1;
        let (x, y) = (i % width, i / width);
        let mut visit = |j: usize| {
            if border[j] == 0 && smoothed[j] < dark {
                border[j] = 1;
                queue.push(j);
            }
        };
        if x > 0 {
            visit(i - 1);
        }
        if x + 1 < width {
            visit(i + 1);
        }
        if y > 0 {
            visit(i - width);
        }
        if y + 1 < height {
            visit(i + width);
        }
    }
    queue.len()
}

/// The corner-search mask of a pyramid level `scale` (= 2^level) times smaller than the frame,
/// `lw × lh` px, from the frame's `border` (`width × height`): `keep` is 0 on a level pixel that
/// covers a border pixel or lies within [`RIM_GAP_PX`] (chessboard, level px) of one, 1 elsewhere.
pub fn keep_mask(
    border: &[u8],
    (width, height): (usize, usize),
    scale: usize,
    (lw, lh): (usize, usize),
    keep: &mut [u8],
) {
    for y in 0..lh {
        for x in 0..lw {
            let rows = (y * scale).min(height - 1)..((y + 1) * scale).min(height);
            let cols = (x * scale).min(width - 1)..((x + 1) * scale).min(width);
            let hit = rows
                .clone()
                .any(|v| border[v * width + cols.start..v * width + cols.end].contains(&1));
            keep[y * lw + x] = u8::from(!hit);
        }
    }
    grow(keep, lw, lh, RIM_GAP_PX);
}

/// Grows the zeros of `keep` by `r` pixels (chessboard distance): a separable min filter.
fn grow(keep: &mut [u8], width: usize, height: usize, r: usize) {
    let src = keep.to_vec();
    for y in 0..height {
        for x in 0..width {
            let (lo, hi) = (x.saturating_sub(r), (x + r).min(width - 1));
            keep[y * width + x] = src[y * width + lo..=y * width + hi]
                .iter()
                .copied()
                .min()
                .unwrap_or(1);
        }
    }
    let src = keep.to_vec();
    for y in 0..height {
        let (lo, hi) = (y.saturating_sub(r), (y + r).min(height - 1));
        for x in 0..width {
            keep[y * width + x] = (lo..=hi).map(|k| src[k * width + x]).min().unwrap_or(1);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A 24 × 20 frame, bright inside a disc of radius 9 around (12, 10), black outside.
    fn disc() -> (Vec<u8>, usize, usize) {
        let (w, h) = (24, 20);
        let img = (0..w * h)
            .map(|i| {
                let (x, y) = ((i % w) as f32 - 12.0, (i / w) as f32 - 10.0);
                if x * x + y * y <= 81.0 { 120 } else { 3 }
            })
            .collect();
        (img, w, h)
    }

    #[test]
    fn a_black_border_is_masked_with_its_gap() {
        let (img, w, h) = disc();
        let (mut border, mut q) = (vec![0; w * h], Vec::new());
        let n = find_border(&img, w, h, &mut border, &mut q);
        assert_eq!(n, img.iter().filter(|&&v| v < 15).count());
        let mut keep = vec![0; w * h];
        keep_mask(&border, (w, h), 1, (w, h), &mut keep);
        // The centre is 7 px (chessboard: black at (5, 3), radius 9.9) from the black: kept;
        // (19, 10), 3 px from the black at (22, 10), is within the gap.
        assert_eq!(keep[10 * w + 12], 1);
        assert_eq!(keep[10 * w + 19], 0);
        assert_eq!(keep[0], 0);
        // Exactly the pixels within 5 (chessboard) of a black pixel are dropped.
        for y in 0..h {
            for x in 0..w {
                let near = (0..h).any(|v| {
                    (0..w).any(|u| img[v * w + u] < 15 && u.abs_diff(x).max(v.abs_diff(y)) <= 5)
                });
                assert_eq!(keep[y * w + x], u8::from(!near), "({x}, {y})");
            }
        }
        // Half the size: a level pixel is dropped when a level pixel within 5 of it has border
        // in its 2 × 2 block.
        let (lw, lh) = (w / 2, h / 2);
        let mut half = vec![0; lw * lh];
        keep_mask(&border, (w, h), 2, (lw, lh), &mut half);
        let holds = |u: usize, v: usize| {
            (0..2).any(|dy| (0..2).any(|dx| border[(2 * v + dy) * w + 2 * u + dx] == 1))
        };
        for y in 0..lh {
            for x in 0..lw {
                let near = (0..lh)
                    .any(|v| (0..lw).any(|u| holds(u, v) && u.abs_diff(x).max(v.abs_diff(y)) <= 5));
                assert_eq!(half[y * lw + x], u8::from(!near), "level 1 ({x}, {y})");
            }
        }
    }

    #[test]
    fn dark_patches_that_are_not_a_border_are_kept() {
        let (w, h) = (20, 16);
        // Two dark frame corners only (a dark doorway on the left): no border.
        let mut img = vec![120u8; w * h];
        for y in 0..h {
            img[y * w..y * w + 4].fill(2);
        }
        let (mut border, mut q) = (vec![1; w * h], Vec::new());
        assert_eq!(find_border(&img, w, h, &mut border, &mut q), 0);
        assert!(border.iter().all(|&b| b == 0));
        // A dark blob in the middle of a bordered frame is not part of the border.
        let (mut img, w, h) = disc();
        img[10 * w + 12] = 0;
        let mut border = vec![0; w * h];
        let n = find_border(&img, w, h, &mut border, &mut q);
        assert_eq!(n, img.iter().filter(|&&v| v < 15).count() - 1);
        assert_eq!(border[10 * w + 12], 0);
    }
}
