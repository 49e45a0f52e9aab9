//! COCO run-length encoded binary masks, byte-compatible with pycocotools.
//!
//! A mask of `h × w` pixels is flattened in column-major order (down each
//! column, then to the next column) and stored as alternating run lengths,
//! zeros first. The compressed `counts` string uses pycocotools' 6-bit
//! character code: 5 payload bits per character, a continuation bit, a sign
//! bit on the last character, and from the fourth run on each run is stored
//! as the difference to the run two places before it.
//!
//! Measures (`area`, `intersection_area`, `iou`) and set operations run on the
//! run lengths directly, without expanding the mask.
//!
//! [`coco`] holds the pycocotools-exact arithmetic (32-bit counters, its
//! bounding boxes, IoU matrices, merges and polygon rasterisation) that the
//! Python bindings' `psg4d.mask` is built on.

use crate::error::RleError;

pub mod coco;

/// A binary mask as COCO run lengths (column-major, zeros first).
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct Rle {
    height: u32,
    width: u32,
    counts: Vec<u32>,
}

impl Rle {
    /// Builds an RLE from raw run lengths, checking that they cover exactly
    /// `height × width` pixels.
    pub fn from_counts(height: u32, width: u32, counts: Vec<u32>) -> Result<Self, RleError> {
        let total: u64 = counts.iter().map(|&c| c as u64).sum();
        let expected = height as u64 * width as u64;
        if total != expected {
            return Err(RleError::WrongTotal {
                height,
                width,
                expected,
                found: total,
            });
        }
        Ok(Self {
            height,
            width,
            counts,
        })
    }

    /// An all-zero mask.
    pub fn empty(height: u32, width: u32) -> Self {
        let n = height as u64 * width as u64;
        let counts = if n == 0 { Vec::new() } else { vec![n as u32] };
        Self {
            height,
            width,
            counts,
        }
    }

    /// Encodes a row-major bitmap (`bits[y * width + x]`, non-zero = set),
    /// the layout images use; runs are taken column-major as COCO does.
    pub fn encode_row_major(height: u32, width: u32, bits: &[u8]) -> Result<Self, RleError> {
        let (h, w) = (height as usize, width as usize);
        if bits.len() != h * w {
            return Err(RleError::BitmapSize {
                height,
                width,
                found: bits.len(),
            });
        }
        Ok(Self::encode_with(height, width, |i| {
            let (x, y) = (i / h.max(1), i % h.max(1));
            bits[y * w + x] != 0
        }))
    }

    /// Encodes a column-major bitmap (`bits[x * height + y]`), the layout of
    /// pycocotools' Fortran-ordered input.
    pub fn encode_column_major(height: u32, width: u32, bits: &[u8]) -> Result<Self, RleError> {
        let n = height as usize * width as usize;
        if bits.len() != n {
            return Err(RleError::BitmapSize {
                height,
                width,
                found: bits.len(),
            });
        }
        Ok(Self::encode_with(height, width, |i| bits[i] != 0))
    }

    /// Encodes the mask of pixels whose row-major label equals `label`.
    pub fn encode_label(height: u32, width: u32, labels: &[u32], label: u32) -> Self {
        let h = height as usize;
        let w = width as usize;
        debug_assert_eq!(labels.len(), h * w);
        Self::encode_with(height, width, |i| {
            let (x, y) = (i / h.max(1), i % h.max(1));
            labels[y * w + x] == label
        })
    }

    /// Builds a mask from ordered, non-overlapping half-open column-major
    /// index ranges of set pixels (touching ranges are merged).
    pub fn from_intervals(height: u32, width: u32, ones: &[(u64, u64)]) -> Self {
        let n = height as u64 * width as u64;
        let mut counts = Vec::with_capacity(ones.len() * 2 + 1);
        let mut pos = 0u64;
        let mut last_end: Option<u64> = None;
        for &(s, e) in ones {
            if e <= s {
                continue;
            }
            if last_end == Some(s) {
                // Extend the previous run of ones.
                let l = counts.len() - 1;
                counts[l] += (e - s) as u32;
            } else {
                counts.push((s - pos) as u32);
                counts.push((e - s) as u32);
            }
            pos = e;
            last_end = Some(e);
        }
        if pos < n {
            counts.push((n - pos) as u32);
        }
        Self {
            height,
            width,
            counts,
        }
    }

    /// One mask per non-zero label of a row-major label image, in a single
    /// column-major pass (`O(pixels)` however many labels there are).
    pub fn encode_labels(
        height: u32,
        width: u32,
        labels: &[u32],
    ) -> Result<std::collections::BTreeMap<u32, Rle>, RleError> {
        let (h, w) = (height as usize, width as usize);
        if labels.len() != h * w {
            return Err(RleError::BitmapSize {
                height,
                width,
                found: labels.len(),
            });
        }
        let mut ranges: std::collections::BTreeMap<u32, Vec<(u64, u64)>> = Default::default();
        let mut i = 0u64;
        let mut current = 0u32;
        let mut start = 0u64;
        for x in 0..w {
            for y in 0..h {
                let l = labels[y * w + x];
                if l != current {
                    if current != 0 {
                        ranges.entry(current).or_default().push((start, i));
                    }
                    current = l;
                    start = i;
                }
                i += 1;
            }
        }
        if current != 0 {
            ranges.entry(current).or_default().push((start, i));
        }
        Ok(ranges
            .into_iter()
            .map(|(l, r)| (l, Rle::from_intervals(height, width, &r)))
            .collect())
    }

    fn encode_with(height: u32, width: u32, bit: impl Fn(usize) -> bool) -> Self {
        let n = height as usize * width as usize;
        let mut counts = Vec::new();
        let mut current = false;
        let mut run = 0u32;
        for i in 0..n {
            let b = bit(i);
            if b != current {
                counts.push(run);
                run = 0;
                current = b;
            }
            run += 1;
        }
        if n > 0 {
            counts.push(run);
        }
        Self {
            height,
            width,
            counts,
        }
    }

    /// Height in pixels.
    pub fn height(&self) -> u32 {
        self.height
    }

    /// Width in pixels.
    pub fn width(&self) -> u32 {
        self.width
    }

    /// `[height, width]`, as the JSON `size` field writes it.
    pub fn size(&self) -> [u32; 2] {
        [self.height, self.width]
    }

    /// The run lengths, zeros first.
    pub fn counts(&self) -> &[u32] {
        &self.counts
    }

    /// Decodes to a row-major bitmap of 0/1 bytes.
    pub fn decode_row_major(&self) -> Vec<u8> {
        let (h, w) = (self.height as usize, self.width as usize);
        let mut out = vec![0u8; h * w];
        for (start, end) in self.ones() {
            for i in start..end {
                let i = i as usize;
                out[(i % h) * w + i / h] = 1;
            }
        }
        out
    }

    /// Decodes to a column-major bitmap of 0/1 bytes.
    pub fn decode_column_major(&self) -> Vec<u8> {
        let n = self.height as usize * self.width as usize;
        let mut out = vec![0u8; n];
        for (start, end) in self.ones() {
            out[start as usize..end as usize].fill(1);
        }
        out
    }

    /// Half-open column-major index ranges of set pixels, in order, skipping
    /// empty runs.
    pub fn ones(&self) -> impl Iterator<Item = (u64, u64)> + '_ {
        let mut pos = 0u64;
        self.counts.iter().enumerate().filter_map(move |(i, &c)| {
            let start = pos;
            pos += c as u64;
            (i % 2 == 1 && c > 0).then_some((start, pos))
        })
    }

    /// Number of set pixels.
    pub fn area(&self) -> u64 {
        self.counts
            .iter()
            .skip(1)
            .step_by(2)
            .map(|&c| c as u64)
            .sum()
    }

    /// Whether no pixel is set.
    pub fn is_empty(&self) -> bool {
        self.area() == 0
    }

    /// Bounding box `[x, y, w, h]` exactly as pycocotools' `toBbox` computes it.
    pub fn bbox(&self) -> [u32; 4] {
        let h = self.height as u64;
        let m = self.counts.len() / 2 * 2;
        if m == 0 || h == 0 {
            return [0; 4];
        }
        let (mut xs, mut ys) = (self.width as u64, h);
        let (mut xe, mut ye) = (0u64, 0u64);
        let mut cc = 0u64;
        let mut xp = 0u64;
        for j in 0..m {
            cc += self.counts[j] as u64;
            let t = cc.wrapping_sub((j % 2) as u64);
            let y = t % h;
            let x = (t - y) / h;
            if j % 2 == 0 {
                xp = x;
            } else if xp < x {
                ys = 0;
                ye = h - 1;
            }
            xs = xs.min(x);
            xe = xe.max(x);
            ys = ys.min(y);
            ye = ye.max(y);
        }
        [
            xs as u32,
            ys as u32,
            (xe - xs + 1) as u32,
            (ye - ys + 1) as u32,
        ]
    }

    /// Number of pixels set in both masks, computed on the runs.
    pub fn intersection_area(&self, other: &Rle) -> Result<u64, RleError> {
        self.check_same_size(other)?;
        Ok(intersect_intervals(self.ones(), other.ones()))
    }

    /// Intersection over union (0 when both masks are empty), on the runs.
    pub fn iou(&self, other: &Rle) -> Result<f64, RleError> {
        let inter = self.intersection_area(other)?;
        let union = self.area() + other.area() - inter;
        Ok(if union == 0 {
            0.0
        } else {
            inter as f64 / union as f64
        })
    }

    /// Pixel-wise union; canonical runs as pycocotools' `merge` returns them.
    pub fn union(&self, other: &Rle) -> Result<Rle, RleError> {
        self.merge(other, |a, b| a || b)
    }

    /// Pixel-wise intersection; canonical runs as pycocotools' `merge(…, intersect=1)`.
    pub fn intersection(&self, other: &Rle) -> Result<Rle, RleError> {
        self.merge(other, |a, b| a && b)
    }

    fn merge(&self, other: &Rle, op: impl Fn(bool, bool) -> bool) -> Result<Rle, RleError> {
        self.check_same_size(other)?;
        let n = self.height as u64 * self.width as u64;
        // Walk the change points of both masks together.
        let mut counts = Vec::new();
        let (mut ia, mut ib) = (0usize, 0usize);
        let (mut ra, mut rb) = (
            self.counts.first().copied().unwrap_or(0) as u64,
            other.counts.first().copied().unwrap_or(0) as u64,
        );
        let (mut va, mut vb) = (false, false);
        let mut value = false;
        let mut run = 0u64;
        let mut pos = 0u64;
        while pos < n {
            while ra == 0 && ia + 1 < self.counts.len() {
                ia += 1;
                ra = self.counts[ia] as u64;
                va = !va;
            }
            while rb == 0 && ib + 1 < other.counts.len() {
                ib += 1;
                rb = other.counts[ib] as u64;
                vb = !vb;
            }
            let step = ra.min(rb);
            let v = op(va, vb);
            if v != value {
                counts.push(run as u32);
                run = 0;
                value = v;
            }
            run += step;
            pos += step;
            ra -= step;
            rb -= step;
        }
        if n > 0 {
            counts.push(run as u32);
        }
        Ok(Rle {
            height: self.height,
            width: self.width,
            counts,
        })
    }

    fn check_same_size(&self, other: &Rle) -> Result<(), RleError> {
        if self.size() != other.size() {
            return Err(RleError::SizeMismatch {
                left: self.size(),
                right: other.size(),
            });
        }
        Ok(())
    }

    /// The compressed `counts` string, byte-identical to pycocotools.
    pub fn to_coco_string(&self) -> String {
        let mut s = String::with_capacity(self.counts.len() * 2);
        for i in 0..self.counts.len() {
            let mut x = self.counts[i] as i64;
            if i > 2 {
                x -= self.counts[i - 2] as i64;
            }
            loop {
                let mut c = x & 0x1f;
                x >>= 5;
                let more = if c & 0x10 != 0 { x != -1 } else { x != 0 };
                if more {
                    c |= 0x20;
                }
                s.push((c as u8 + 48) as char);
                if !more {
                    break;
                }
            }
        }
        s
    }

    /// Parses a compressed `counts` string for a mask of `height × width`.
    /// Fails on characters outside the code, a truncated last value,
    /// negative runs, and runs that do not cover the mask exactly.
    pub fn from_coco_string(height: u32, width: u32, s: &str) -> Result<Self, RleError> {
        let bytes = s.as_bytes();
        let mut counts: Vec<u32> = Vec::new();
        let mut p = 0usize;
        let limit = height as u64 * width as u64;
        let mut total = 0u64;
        while p < bytes.len() {
            let mut x: i64 = 0;
            let mut k = 0u32;
            loop {
                let Some(&byte) = bytes.get(p) else {
                    return Err(RleError::Truncated { offset: p });
                };
                if !(48..48 + 64).contains(&byte) {
                    return Err(RleError::BadChar {
                        offset: p,
                        found: byte as char,
                    });
                }
                if k >= 7 {
                    return Err(RleError::Overflow { offset: p });
                }
                let c = (byte - 48) as i64;
                x |= (c & 0x1f) << (5 * k);
                p += 1;
                k += 1;
                if c & 0x20 == 0 {
                    if c & 0x10 != 0 {
                        x |= -1i64 << (5 * k);
                    }
                    break;
                }
            }
            let m = counts.len();
            if m > 2 {
                x += counts[m - 2] as i64;
            }
            if x < 0 || x > u32::MAX as i64 {
                return Err(RleError::NegativeRun { index: m, value: x });
            }
            total += x as u64;
            if total > limit {
                return Err(RleError::WrongTotal {
                    height,
                    width,
                    expected: limit,
                    found: total,
                });
            }
            counts.push(x as u32);
        }
        Self::from_counts(height, width, counts)
    }
}

/// Total overlap of two ordered lists of half-open intervals.
pub(crate) fn intersect_intervals(
    a: impl Iterator<Item = (u64, u64)>,
    b: impl Iterator<Item = (u64, u64)>,
) -> u64 {
    let mut a = a.peekable();
    let mut b = b.peekable();
    let mut total = 0u64;
    while let (Some(&(sa, ea)), Some(&(sb, eb))) = (a.peek(), b.peek()) {
        let lo = sa.max(sb);
        let hi = ea.min(eb);
        if hi > lo {
            total += hi - lo;
        }
        if ea <= eb {
            a.next();
        } else {
            b.next();
        }
    }
    total
}

#[cfg(test)]
mod tests {
    use super::*;

    fn bitmap(h: usize, w: usize, rows: &[&str]) -> Vec<u8> {
        assert_eq!(rows.len(), h);
        rows.iter()
            .flat_map(|r| {
                assert_eq!(r.len(), w);
                r.bytes().map(|b| (b == b'#') as u8)
            })
            .collect()
    }

    #[test]
    fn encodes_column_major_zeros_first() {
        // Column 0: 1,0 ; column 1: 1,1 ; column 2: 0,0
        let bits = bitmap(2, 3, &["##.", ".#."]);
        let rle = Rle::encode_row_major(2, 3, &bits).unwrap();
        assert_eq!(rle.counts(), &[0, 1, 1, 2, 2]);
        assert_eq!(rle.area(), 3);
        assert_eq!(rle.bbox(), [0, 0, 2, 2]);
        assert_eq!(rle.decode_row_major(), bits);
    }

    #[test]
    fn string_round_trip_and_delta_rule() {
        let rle = Rle::from_counts(10, 10, vec![5, 20, 3, 40, 32]).unwrap();
        let s = rle.to_coco_string();
        // 5 -> '5'; 20 -> 20 = 0b10100 needs a continuation (sign bit set): 'T' then '0'...
        assert_eq!(Rle::from_coco_string(10, 10, &s).unwrap(), rle);
    }

    #[test]
    fn rejects_runs_past_the_mask() {
        // "1" then ";" : counts 1, 11 -> 12 pixels in a 2x3 mask.
        let err = Rle::from_coco_string(2, 3, "1;").unwrap_err();
        assert_eq!(
            err.to_string(),
            "run lengths cover 12 pixels, expected 6 for a 2x3 mask"
        );
        let err = Rle::from_coco_string(2, 3, "1").unwrap_err();
        assert_eq!(
            err.to_string(),
            "run lengths cover 1 pixels, expected 6 for a 2x3 mask"
        );
    }

    #[test]
    fn rejects_bad_characters_and_truncation() {
        assert_eq!(
            Rle::from_coco_string(2, 3, "1 5").unwrap_err().to_string(),
            "invalid character ' ' at offset 1 (expected '0'..='o')"
        );
        // 'P' = 48+32: continuation bit set on the last character.
        assert_eq!(
            Rle::from_coco_string(2, 3, "P").unwrap_err().to_string(),
            "string ends inside a value at offset 1"
        );
    }

    #[test]
    fn merge_and_iou_on_runs() {
        let a = Rle::encode_row_major(2, 3, &bitmap(2, 3, &["##.", "..."])).unwrap();
        let b = Rle::encode_row_major(2, 3, &bitmap(2, 3, &[".##", ".#."])).unwrap();
        assert_eq!(a.intersection_area(&b).unwrap(), 1);
        assert_eq!(a.iou(&b).unwrap(), 1.0 / 4.0);
        let u = a.union(&b).unwrap();
        assert_eq!(u.decode_row_major(), bitmap(2, 3, &["###", ".#."]));
        let i = a.intersection(&b).unwrap();
        assert_eq!(i.decode_row_major(), bitmap(2, 3, &[".#.", "..."]));
        assert_eq!(i.counts(), &[2, 1, 3]);
        let c = Rle::empty(3, 2);
        assert_eq!(
            a.iou(&c).unwrap_err().to_string(),
            "masks differ in size: [2, 3] vs [3, 2]"
        );
    }

    #[test]
    fn encode_labels_matches_per_label_encoding() {
        let labels = vec![0, 3, 3, 7, 3, 0, 7, 7, 0, 3, 3, 3];
        let all = Rle::encode_labels(3, 4, &labels).unwrap();
        assert_eq!(all.keys().copied().collect::<Vec<_>>(), vec![3, 7]);
        for (&l, rle) in &all {
            assert_eq!(rle, &Rle::encode_label(3, 4, &labels, l));
        }
        assert_eq!(
            Rle::from_intervals(1, 6, &[(0, 2), (2, 3), (5, 6)]).counts(),
            &[0, 3, 2, 1]
        );
    }

    #[test]
    fn empty_masks() {
        let e = Rle::empty(4, 5);
        assert_eq!(e.counts(), &[20]);
        assert_eq!(e.to_coco_string(), "d0");
        assert_eq!(e.iou(&e).unwrap(), 0.0);
        assert_eq!(e.bbox(), [0, 0, 0, 0]);
        let z = Rle::empty(0, 0);
        assert_eq!(z.counts(), &[] as &[u32]);
        assert_eq!(z.to_coco_string(), "");
        assert_eq!(Rle::from_coco_string(0, 0, "").unwrap(), z);
    }
}
