//! The arithmetic of pycocotools' `maskApi.c` (version 2.0.11), reproduced
//! exactly so that results match pycocotools bit for bit: the compressed
//! strings, the 32-bit unsigned areas, the bounding boxes (including their
//! quirks), the IoU matrices with their box pre-filter, the merges and the
//! polygon and box rasteriser.
//!
//! Unlike the methods of [`Rle`], which use 64-bit arithmetic and report
//! mismatched sizes as errors, these functions keep the C library's
//! behaviour: counters wrap at 2³², masks of different sizes give `-1` IoUs
//! or an empty merge. The Python bindings (`psg4d.mask`) only convert
//! objects and call into this module.
//!
//! Masks are column-major (down each column, then to the next one) and run
//! lengths start with a run of zeros, as everywhere in [`crate::rle`].

use super::Rle;

/// Run lengths of a column-major mask, zeros first.
///
/// A new run starts wherever the byte value changes (not only between zero
/// and non-zero), exactly as pycocotools' `encode` does, so only masks of
/// two values (0/1, 0/255, bools) give meaningful RLEs. An empty mask gives
/// the single run `[0]`.
pub fn encode_counts(column_major: &[u8]) -> Vec<u32> {
    let t = column_major;
    let mut cnts = Vec::new();
    let (mut p, mut start, mut i) = (0u8, 0usize, 0usize);
    let n = t.len();
    while i < n {
        // Skip the bytes equal to the current value, 8 at a time first.
        let word = u64::from_ne_bytes([p; 8]);
        while i + 8 <= n && u64::from_ne_bytes(t[i..i + 8].try_into().expect("8 bytes")) == word {
            i += 8;
        }
        while i < n && t[i] == p {
            i += 1;
        }
        if i < n {
            cnts.push((i - start) as u32);
            start = i;
            p = t[i];
        }
    }
    cnts.push((n - start) as u32);
    cnts
}

/// The compressed `counts` string of a list of run lengths, as the ASCII
/// bytes pycocotools produces.
///
/// Each value is written 5 bits at a time, least significant first, as the
/// characters `'0'..='o'` (bit 5 = more characters follow, bit 4 of the
/// last character = sign); from the fourth run on, the difference to the
/// run two places earlier is written instead of the run itself.
pub fn counts_string(counts: &[u32]) -> Vec<u8> {
    let mut s = Vec::with_capacity(counts.len() * 2);
    for i in 0..counts.len() {
        let mut x = counts[i] as i64;
        if i > 2 {
            x -= counts[i - 2] as i64;
        }
        loop {
            let mut c = (x & 0x1f) as u8;
            x >>= 5;
            let more = if c & 0x10 != 0 { x != -1 } else { x != 0 };
            if more {
                c |= 0x20;
            }
            s.push(c + 48);
            if !more {
                break;
            }
        }
    }
    s
}

/// Number of set pixels: the sum of the odd-indexed runs, in 32-bit
/// unsigned arithmetic that wraps as the C code's does.
pub fn area(counts: &[u32]) -> u32 {
    counts
        .iter()
        .skip(1)
        .step_by(2)
        .fold(0u32, |a, &c| a.wrapping_add(c))
}

/// Bounding box `[x, y, width, height]` of an `h × w` mask, computed as
/// pycocotools' `toBbox` does.
///
/// A run of ones that spans more than one column widens the box to the full
/// height; otherwise the box follows the rows the runs cover. Fewer than two
/// runs (no run of ones at all) give `[0, 0, 0, 0]`; an all-zero mask with
/// two or more runs gives pycocotools' `[w, h, 1 - w, 1 - h]` read as
/// wrapped 32-bit values. A trailing run of zeros after an odd number of
/// runs is ignored.
pub fn bbox(h: u32, w: u32, counts: &[u32]) -> [f64; 4] {
    let m = counts.len() / 2 * 2;
    if m == 0 {
        return [0.0; 4];
    }
    let (mut xs, mut ys, mut xe, mut ye) = (w, h, 0u32, 0u32);
    let mut cc = 0u32;
    for (j, &run) in counts.iter().enumerate().take(m) {
        let start = cc;
        cc = cc.wrapping_add(run);
        if j % 2 == 0 || run == 0 || h == 0 {
            continue;
        }
        let y_start = start % h;
        let x_start = (start - y_start) / h;
        let last = cc.wrapping_sub(1);
        let y_end = last % h;
        let x_end = (last - y_end) / h;
        xs = xs.min(x_start);
        xe = xe.max(x_end);
        if x_start < x_end {
            ys = 0;
            ye = h - 1;
        } else {
            ys = ys.min(y_start);
            ye = ye.max(y_end);
        }
    }
    [
        xs as f64,
        ys as f64,
        xe.wrapping_sub(xs).wrapping_add(1) as f64,
        ye.wrapping_sub(ys).wrapping_add(1) as f64,
    ]
}

/// IoUs of every detection box against one ground-truth box (boxes are
/// `[x, y, width, height]`): `out[d]` for `detections[d]`, 0 where the boxes
/// do not overlap. With `crowd`, the overlap is divided by the detection's
/// area instead of the union.
///
/// This fills one column of pycocotools' `iou` matrix for boxes; `out` is
/// written for `min(detections.len(), out.len())` entries.
pub fn box_iou_column(detections: &[[f64; 4]], gt: [f64; 4], crowd: bool, out: &mut [f64]) {
    let ga = gt[2] * gt[3];
    for (d, out) in detections.iter().zip(out.iter_mut()) {
        let da = d[2] * d[3];
        *out = 0.0;
        let w = (d[2] + d[0]).min(gt[2] + gt[0]) - d[0].max(gt[0]);
        if w <= 0.0 {
            continue;
        }
        let h = (d[3] + d[1]).min(gt[3] + gt[1]) - d[1].max(gt[1]);
        if h <= 0.0 {
            continue;
        }
        let i = w * h;
        let u = if crowd { da } else { da + ga - i };
        *out = i / u;
    }
}

/// A mask with what [`rle_iou_column`] needs of it computed once: its runs
/// of ones as half-open column-major pixel ranges, its [`area`] and its
/// [`bbox`].
#[derive(Debug, Clone)]
pub struct PreparedRle<'a> {
    rle: &'a Rle,
    ones: Vec<(u64, u64)>,
    area: u32,
    bbox: [f64; 4],
}

impl<'a> PreparedRle<'a> {
    /// Prepares `rle` for IoU computations.
    pub fn new(rle: &'a Rle) -> Self {
        PreparedRle {
            rle,
            ones: rle.ones().collect(),
            area: area(rle.counts()),
            bbox: bbox(rle.height(), rle.width(), rle.counts()),
        }
    }

    /// The mask.
    pub fn rle(&self) -> &'a Rle {
        self.rle
    }

    /// Its [`area`] (32-bit, as pycocotools computes it).
    pub fn area(&self) -> u32 {
        self.area
    }

    /// Its [`bbox`].
    pub fn bbox(&self) -> [f64; 4] {
        self.bbox
    }
}

/// Pixels set in both masks, from their sorted lists of ranges of ones.
///
/// Ranges that end before the other list begins are skipped by binary
/// search, and the walk stops once either list is past the other's end.
/// This counts the same pixels as `rleIou`'s run-by-run walk.
fn intersection(a: &[(u64, u64)], b: &[(u64, u64)]) -> u64 {
    let (Some(a_last), Some(b_last)) = (a.last(), b.last()) else {
        return 0;
    };
    let (a_end, b_end) = (a_last.1, b_last.1);
    let mut i = a.partition_point(|r| r.1 <= b[0].0);
    let mut j = b.partition_point(|r| r.1 <= a[0].0);
    let mut total = 0u64;
    while i < a.len() && j < b.len() {
        let (sa, ea) = a[i];
        let (sb, eb) = b[j];
        if sa >= b_end || sb >= a_end {
            break;
        }
        let (lo, hi) = (sa.max(sb), ea.min(eb));
        if hi > lo {
            total += hi - lo;
        }
        if ea <= eb {
            i += 1;
        } else {
            j += 1;
        }
    }
    total
}

/// Mask IoUs of every detection against one ground truth, pycocotools'
/// `iou` for RLEs: `out[d]` for `detections[d]`.
///
/// `detection_boxes[d]` must be `detections[d].bbox()` (passed separately
/// so that callers computing many columns collect the boxes once). As in
/// the C code the boxes are compared first ([`box_iou_column`]) and only
/// pairs whose boxes overlap are measured on the runs; such a pair of masks
/// of different sizes scores `-1`. With `crowd`, the intersection is
/// divided by the detection's area instead of the union. Areas, the
/// intersection and the union are 32-bit unsigned, as in C.
pub fn rle_iou_column(
    detections: &[PreparedRle],
    detection_boxes: &[[f64; 4]],
    gt: &PreparedRle,
    crowd: bool,
    out: &mut [f64],
) {
    box_iou_column(detection_boxes, gt.bbox, crowd, out);
    for (d, out) in detections.iter().zip(out.iter_mut()) {
        if out.is_nan() || *out <= 0.0 {
            continue;
        }
        if d.rle.size() != gt.rle.size() {
            *out = -1.0;
            continue;
        }
        let i = intersection(&d.ones, &gt.ones) as u32;
        let u = if i == 0 {
            1
        } else if crowd {
            d.area
        } else {
            d.area.wrapping_add(gt.area).wrapping_sub(i)
        };
        *out = i as f64 / u as f64;
    }
}

/// Union (or with `intersect`, intersection) of all `masks`, as
/// `(height, width, counts)`, pycocotools' `merge`.
///
/// No masks, or masks of different sizes, give the empty `0 × 0` result
/// `(0, 0, [])`. One mask is returned as it is; otherwise the runs are the
/// canonical ones (no empty runs except possibly the first).
pub fn merge(masks: &[Rle], intersect: bool) -> (u32, u32, Vec<u32>) {
    let Some(first) = masks.first() else {
        return (0, 0, Vec::new());
    };
    let (h, w) = (first.height(), first.width());
    let mut cnts = first.counts().to_vec();
    for b in &masks[1..] {
        if b.size() != first.size() {
            return (0, 0, Vec::new());
        }
        let b = b.counts();
        let cap = cnts.len() + b.len() + 1;
        let a = std::mem::replace(&mut cnts, Vec::with_capacity(cap));
        let mut ca = a.first().copied().unwrap_or(0);
        let mut cb = b.first().copied().unwrap_or(0);
        let (mut v, mut va, mut vb) = (false, false, false);
        let (mut ia, mut ib) = (1usize, 1usize);
        let mut cc = 0u32;
        let mut ct = 1u64;
        let mut steps = a.len() + b.len() + 2;
        while ct > 0 && steps > 0 {
            steps -= 1;
            let c = ca.min(cb);
            cc = cc.wrapping_add(c);
            ca -= c;
            if ca == 0 && ia < a.len() {
                ca = a[ia];
                ia += 1;
                va = !va;
            }
            cb -= c;
            if cb == 0 && ib < b.len() {
                cb = b[ib];
                ib += 1;
                vb = !vb;
            }
            ct = ca as u64 + cb as u64;
            let vp = v;
            v = if intersect { va && vb } else { va || vb };
            if v != vp || ct == 0 {
                cnts.push(cc);
                cc = 0;
            }
        }
    }
    (h, w, cnts)
}

/// Writes masks one after another into `out` as column-major 0/1 bytes
/// (`out` must be zeroed): mask `k` fills `out[k * a..(k + 1) * a]`, where
/// `a` is the pixel count of the first mask. All masks must share that
/// size; masks beyond the end of `out` are left out.
pub fn decode_into(masks: &[Rle], out: &mut [u8]) {
    let a = masks
        .first()
        .map(|r| r.height() as usize * r.width() as usize)
        .unwrap_or(0);
    for (r, chunk) in masks.iter().zip(out.chunks_mut(a.max(1))) {
        for (s, e) in r.ones() {
            chunk[s as usize..e as usize].fill(1);
        }
    }
}

/// C's `(int)x` as x86-64 compiles it (`cvttsd2si`): truncation toward
/// zero, and `INT_MIN` for NaN and for values outside the `int` range.
fn c_int(x: f64) -> i32 {
    if x.is_nan() || x >= 2147483648.0 || x <= -2147483649.0 {
        i32::MIN
    } else {
        // In range: `as` truncates toward zero exactly like the C cast.
        x as i32
    }
}

/// The largest number of boundary points (at 5× upsampling) a polygon may
/// need; larger ones are refused rather than allocated, as the C code would.
pub const MAX_POLYGON_POINTS: u64 = 1 << 27;

/// A polygon too large to rasterise: its boundary would need `points`
/// points, more than [`MAX_POLYGON_POINTS`].
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error(
    "polygon boundary needs {points} points at 5x upsampling, more than {}",
    MAX_POLYGON_POINTS
)]
pub struct PolygonTooLarge {
    /// Boundary points the polygon would need.
    pub points: u64,
}

/// Run lengths of the polygon `xy` (`x0, y0, x1, y1, ...`, in pixels)
/// rasterised into an `h × w` mask, pycocotools' `frPyObjects` for one
/// polygon.
///
/// The outline is traced on a grid 5 times finer than the pixels, the
/// points where it crosses pixel rows are brought back to pixel
/// coordinates, and the pixels between successive crossings of each column
/// are set. No points give the all-zero mask `[h × w]` (32-bit, wrapping);
/// an odd trailing coordinate is ignored.
pub fn polygon_counts(xy: &[f64], h: u32, w: u32) -> Result<Vec<u32>, PolygonTooLarge> {
    let k = xy.len() / 2;
    let hw = (h as u64 * w as u64) as u32;
    if k == 0 {
        return Ok(vec![hw]);
    }
    let scale = 5.0f64;
    let mut x: Vec<i32> = (0..k).map(|j| c_int(scale * xy[j * 2] + 0.5)).collect();
    let mut y: Vec<i32> = (0..k).map(|j| c_int(scale * xy[j * 2 + 1] + 0.5)).collect();
    x.push(x[0]);
    y.push(y[0]);
    let mut m = 0u64;
    for j in 0..k {
        let dx = x[j].wrapping_sub(x[j + 1]).wrapping_abs() as u32;
        let dy = y[j].wrapping_sub(y[j + 1]).wrapping_abs() as u32;
        m += dx.max(dy).wrapping_add(1) as u64;
    }
    if m > MAX_POLYGON_POINTS {
        return Err(PolygonTooLarge { points: m });
    }
    let mut u: Vec<i32> = vec![0; m as usize];
    let mut v: Vec<i32> = vec![0; m as usize];
    let mut at = 0usize;
    for j in 0..k {
        let (mut xs, mut xe, mut ys, mut ye) = (x[j], x[j + 1], y[j], y[j + 1]);
        let dx = xe.wrapping_sub(xs).wrapping_abs();
        let dy = ys.wrapping_sub(ye).wrapping_abs();
        let flip = (dx >= dy && xs > xe) || (dx < dy && ys > ye);
        if flip {
            std::mem::swap(&mut xs, &mut xe);
            std::mem::swap(&mut ys, &mut ye);
        }
        let s = if dx >= dy {
            ye.wrapping_sub(ys) as f64 / dx as f64
        } else {
            xe.wrapping_sub(xs) as f64 / dy as f64
        };
        // Steps d = 0..=len with t = d, or t = len - d when flipped; the
        // major axis advances by t, the minor one by round(s * t).
        let len = if dx >= dy { dx } else { dy };
        let count = (len as i64 + 1).max(0) as usize;
        let (major, minor) = if dx >= dy {
            (&mut u[at..at + count], &mut v[at..at + count])
        } else {
            (&mut v[at..at + count], &mut u[at..at + count])
        };
        let (m0, n0) = if dx >= dy { (xs, ys) } else { (ys, xs) };
        for (d, (a, b)) in major.iter_mut().zip(minor.iter_mut()).enumerate() {
            let d = d as i32;
            let t = if flip { len - d } else { d };
            *a = t.wrapping_add(m0);
            *b = c_int(n0 as f64 + s * t as f64 + 0.5);
        }
        at += count;
    }
    u.truncate(at);
    v.truncate(at);
    // Points along the y-boundary, downsampled.
    let mut bx: Vec<i32> = Vec::new();
    let mut by: Vec<i32> = Vec::new();
    let w_last = (w as u64).wrapping_sub(1) as f64;
    for j in 1..u.len() {
        if u[j] == u[j - 1] {
            continue;
        }
        let mut xd = (if u[j] < u[j - 1] {
            u[j]
        } else {
            u[j].wrapping_sub(1)
        }) as f64;
        xd = (xd + 0.5) / scale - 0.5;
        if xd.floor() != xd || xd < 0.0 || xd > w_last {
            continue;
        }
        let mut yd = (if v[j] < v[j - 1] { v[j] } else { v[j - 1] }) as f64;
        yd = (yd + 0.5) / scale - 0.5;
        if yd < 0.0 {
            yd = 0.0;
        } else if yd > h as f64 {
            yd = h as f64;
        }
        yd = yd.ceil();
        bx.push(c_int(xd));
        by.push(c_int(yd));
    }
    // RLE from the boundary points.
    let mut a: Vec<u32> = bx
        .iter()
        .zip(&by)
        .map(|(&x, &y)| x.wrapping_mul(h as i32).wrapping_add(y) as u32)
        .collect();
    a.push(hw);
    a.sort_unstable();
    let mut p = 0u32;
    for aj in a.iter_mut() {
        let t = *aj;
        *aj = aj.wrapping_sub(p);
        p = t;
    }
    let mut b = vec![a[0]];
    let mut j = 1;
    while j < a.len() {
        if a[j] > 0 {
            b.push(a[j]);
            j += 1;
        } else {
            j += 1;
            if j < a.len() {
                let l = b.len() - 1;
                b[l] = b[l].wrapping_add(a[j]);
                j += 1;
            }
        }
    }
    Ok(b)
}

/// Run lengths of the box `[x, y, width, height]` rasterised into an
/// `h × w` mask: [`polygon_counts`] of its four corners, as pycocotools'
/// `frPyObjects` does for boxes.
pub fn box_counts(bbox: [f64; 4], h: u32, w: u32) -> Result<Vec<u32>, PolygonTooLarge> {
    let (xs, ys) = (bbox[0], bbox[1]);
    let (xe, ye) = (xs + bbox[2], ys + bbox[3]);
    polygon_counts(&[xs, ys, xs, ye, xe, ye, xe, ys], h, w)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A column-major mask from rows of `#` (set) and `.` (clear).
    fn mask(rows: &[&str]) -> (u32, u32, Vec<u8>) {
        let h = rows.len();
        let w = rows[0].len();
        let mut out = vec![0u8; h * w];
        for (y, row) in rows.iter().enumerate() {
            assert_eq!(row.len(), w);
            for (x, c) in row.bytes().enumerate() {
                out[x * h + y] = (c == b'#') as u8;
            }
        }
        (h as u32, w as u32, out)
    }

    fn rle(rows: &[&str]) -> Rle {
        let (h, w, bits) = mask(rows);
        Rle::from_counts(h, w, encode_counts(&bits)).unwrap()
    }

    fn string(counts: &[u32]) -> String {
        String::from_utf8(counts_string(counts)).unwrap()
    }

    /// [`rle_iou_column`] for one detection.
    fn iou(d: &PreparedRle, g: &PreparedRle, crowd: bool) -> f64 {
        let mut out = [f64::NAN];
        rle_iou_column(std::slice::from_ref(d), &[d.bbox()], g, crowd, &mut out);
        out[0]
    }

    #[test]
    fn small_mask_counts_string_area_and_box() {
        // Column-major: 0 1 | 1 0 | 1 1 -> runs 1, 2, 1, 2.
        let (h, w, bits) = mask(&[".##", "#.#"]);
        let counts = encode_counts(&bits);
        assert_eq!(counts, [1, 2, 1, 2]);
        // pycocotools: {'size': [2, 3], 'counts': b'1210'}, area 4, box [0, 0, 3, 2].
        assert_eq!(string(&counts), "1210");
        assert_eq!(area(&counts), 4);
        assert_eq!(bbox(h, w, &counts), [0.0, 0.0, 3.0, 2.0]);
    }

    #[test]
    fn counts_string_continuation_delta_and_sign() {
        // A 6x3 block (rows 2..8, columns 3..6) and pixel (9, 9) of a 10x10 mask.
        let mut rows = vec![String::from(".........."); 10];
        for row in &mut rows[2..8] {
            row.replace_range(3..6, "###");
        }
        rows[9].replace_range(9..10, "#");
        let rows: Vec<&str> = rows.iter().map(String::as_str).collect();
        let (h, w, bits) = mask(&rows);
        let counts = encode_counts(&bits);
        assert_eq!(counts, [32, 6, 4, 6, 4, 6, 41, 1]);
        // 32 needs two characters ('P' = continuation, '1'); runs 3..5 are
        // deltas of 0; 41 - 4 = 37 -> "U1"; 1 - 6 = -5 -> 'K' (sign bit).
        assert_eq!(string(&counts), "P164000U1K");
        assert_eq!(area(&counts), 19);
        // The runs never span two columns, so the box follows the rows.
        assert_eq!(bbox(h, w, &counts), [3.0, 2.0, 7.0, 8.0]);
        // 40 ones in one row of 40 columns: "0X1"; 40 zeros then 3 ones: "X13".
        assert_eq!(string(&[0, 40]), "0X1");
        assert_eq!(string(&[40, 3]), "X13");
        assert_eq!(string(&[]), "");
    }

    #[test]
    fn encode_splits_on_every_value_change() {
        // pycocotools encodes [[0, 1, 2], [2, 1, 0]] as b'1120O'.
        let counts = encode_counts(&[0, 2, 1, 1, 2, 0]);
        assert_eq!(counts, [1, 1, 2, 1, 1]);
        assert_eq!(string(&counts), "1120O");
        assert_eq!(encode_counts(&[]), [0]);
        assert_eq!(encode_counts(&[1; 20]), [0, 20]);
        // Long runs go through the 8-bytes-at-a-time path.
        let mut long = vec![0u8; 19];
        long.extend([1u8; 17]);
        long.extend([0u8; 3]);
        assert_eq!(encode_counts(&long), [19, 17, 3]);
    }

    #[test]
    fn box_of_runs_spanning_columns_and_edge_cases() {
        // A run of ones from (1, 0) to (0, 1) spans two columns: full height.
        assert_eq!(bbox(3, 3, &[1, 3, 5]), [0.0, 0.0, 2.0, 3.0]);
        assert_eq!(bbox(2, 2, &[4]), [0.0; 4]);
        assert_eq!(bbox(0, 0, &[]), [0.0; 4]);
        // No ones with two runs: pycocotools' wrapped [w, h, 1 - w, 1 - h].
        assert_eq!(
            bbox(2, 3, &[6, 0]),
            [3.0, 2.0, (u32::MAX - 1) as f64, u32::MAX as f64]
        );
        // 32-bit wrapping area.
        assert_eq!(area(&[0, u32::MAX, 0, 2]), 1);
    }

    #[test]
    fn mask_iou_by_hand() {
        // a = "##." / "...": pixels 0, 2; b = ".##" / ".#.": pixels 2, 3, 4.
        let a = rle(&["##.", "..."]);
        let b = rle(&[".##", ".#."]);
        assert_eq!(a.counts(), [0, 1, 1, 1, 3]);
        assert_eq!(string(a.counts()), "01102");
        assert_eq!(string(b.counts()), "231");
        let (pa, pb) = (PreparedRle::new(&a), PreparedRle::new(&b));
        assert_eq!((pa.area(), pb.area()), (2, 3));
        assert_eq!(pa.bbox(), [0.0, 0.0, 2.0, 1.0]);
        assert_eq!(pb.bbox(), [1.0, 0.0, 2.0, 2.0]);
        assert!(std::ptr::eq(pa.rle(), &a));
        // One pixel in common: 1 / (2 + 3 - 1), crowd: 1 / 2.
        assert_eq!(iou(&pa, &pb, false), 0.25);
        assert_eq!(iou(&pa, &pb, true), 0.5);
        // Self IoU, and boxes that do not overlap at all.
        assert_eq!(iou(&pb, &pb, false), 1.0);
        let c = rle(&["...", "#.."]);
        assert_eq!(iou(&PreparedRle::new(&c), &pb, false), 0.0);
        // A whole column: out[d] for each detection.
        let mut out = [7.0; 3];
        let dt = [pa.clone(), pb.clone(), PreparedRle::new(&c)];
        let boxes: Vec<[f64; 4]> = dt.iter().map(PreparedRle::bbox).collect();
        rle_iou_column(&dt, &boxes, &pb, false, &mut out);
        assert_eq!(out, [0.25, 1.0, 0.0]);
    }

    #[test]
    fn mask_iou_overlapping_boxes_but_disjoint_pixels() {
        // The boxes overlap, the pixels do not: the union is taken as 1.
        let a = rle(&["#.", ".#"]);
        let b = rle(&[".#", "#."]);
        let (pa, pb) = (PreparedRle::new(&a), PreparedRle::new(&b));
        assert_eq!(pa.bbox(), pb.bbox());
        assert_eq!(iou(&pa, &pb, false), 0.0);
    }

    #[test]
    fn masks_of_different_sizes_score_minus_one() {
        let a = Rle::from_counts(4, 5, vec![0, 20]).unwrap();
        let b = Rle::from_counts(5, 4, vec![0, 20]).unwrap();
        assert_eq!(
            iou(&PreparedRle::new(&a), &PreparedRle::new(&b), false),
            -1.0
        );
    }

    #[test]
    fn box_ious_match_pycocotools() {
        let dt = [[0.0, 0.0, 2.0, 2.0], [1.0, 1.0, 3.0, 4.5]];
        let gt = [
            [1.0, 1.0, 2.0, 2.0],
            [0.5, 0.0, 1.0, 1.0],
            [9.0, 9.0, 1.0, 1.0],
        ];
        let crowd = [false, true, false];
        // pycocotools: [[1/7, 0.25, 0], [8/27, 0, 0]].
        let expected = [[1.0 / 7.0, 8.0 / 27.0], [0.25, 0.0], [0.0, 0.0]];
        for j in 0..3 {
            let mut col = [7.0; 2];
            box_iou_column(&dt, gt[j], crowd[j], &mut col);
            assert_eq!(col, expected[j], "column {j}");
        }
    }

    #[test]
    fn merge_union_and_intersection() {
        let a = rle(&["##.", "..."]);
        let b = rle(&[".##", ".#."]);
        let both = [a.clone(), b.clone()];
        // pycocotools: union b'01120' = [0, 1, 1, 3, 1], intersection b'213' = [2, 1, 3].
        let (h, w, u) = merge(&both, false);
        assert_eq!((h, w), (2, 3));
        assert_eq!(u, [0, 1, 1, 3, 1]);
        assert_eq!(string(&u), "01120");
        let (_, _, i) = merge(&both, true);
        assert_eq!(i, [2, 1, 3]);
        assert_eq!(string(&i), "213");
        assert_eq!(
            merge(std::slice::from_ref(&a), false),
            (2, 3, a.counts().to_vec())
        );
        assert_eq!(merge(&[], false), (0, 0, vec![]));
        let other = Rle::empty(3, 2);
        assert_eq!(merge(&[a, other], false), (0, 0, vec![]));
    }

    #[test]
    fn decode_into_writes_each_mask_in_turn() {
        let a = rle(&["##.", "..."]);
        let b = rle(&[".##", ".#."]);
        let mut out = vec![0u8; 12];
        decode_into(&[a, b], &mut out);
        assert_eq!(out, [1, 0, 1, 0, 0, 0, 0, 0, 1, 1, 1, 0]);
        decode_into(&[], &mut []);
    }

    #[test]
    fn unit_squares_rasterise_to_one_pixel() {
        // pycocotools: [1, 1, 1, 2, 2, 2, 2, 1] in 4x4 is b'51:' (pixel (1, 1)).
        let c = polygon_counts(&[1.0, 1.0, 1.0, 2.0, 2.0, 2.0, 2.0, 1.0], 4, 4).unwrap();
        assert_eq!(c, [5, 1, 10]);
        assert_eq!(string(&c), "51:");
        // The unit square at the origin in 3x3: pixel (0, 0), b'018'.
        let c = polygon_counts(&[0.0, 0.0, 0.0, 1.0, 1.0, 1.0, 1.0, 0.0], 3, 3).unwrap();
        assert_eq!(c, [0, 1, 8]);
        assert_eq!(string(&c), "018");
    }

    #[test]
    fn polygons_and_boxes_match_pycocotools() {
        // A 2x2 square: pixels (1..3, 1..3) of 5x5, b'62309'.
        let sq = polygon_counts(&[1.0, 1.0, 1.0, 3.0, 3.0, 3.0, 3.0, 1.0], 5, 5).unwrap();
        assert_eq!(sq, [6, 2, 3, 2, 12]);
        assert_eq!(string(&sq), "62309");
        assert_eq!(box_counts([1.0, 1.0, 2.0, 2.0], 5, 5).unwrap(), sq);
        // A triangle: pixels (1, 1) and (2, 1), b'61409'.
        let tri = polygon_counts(&[0.5, 0.5, 3.5, 0.5, 2.0, 3.0], 5, 5).unwrap();
        assert_eq!(tri, [6, 1, 4, 1, 13]);
        assert_eq!(string(&tri), "61409");
        // A box with fractional corners: rows 0..2 of columns 1..4, b'5230005'.
        let bx = box_counts([0.5, 0.0, 3.0, 1.5], 5, 5).unwrap();
        assert_eq!(bx, [5, 2, 3, 2, 3, 2, 8]);
        assert_eq!(string(&bx), "5230005");
        assert_eq!(area(&bx), 6);
    }

    #[test]
    fn polygon_edge_cases() {
        assert_eq!(polygon_counts(&[], 4, 5).unwrap(), [20]);
        assert_eq!(polygon_counts(&[1.0], 4, 5).unwrap(), [20]);
        // A degenerate polygon in an empty mask: pycocotools gives b'0'.
        assert_eq!(polygon_counts(&[0.0; 6], 0, 0).unwrap(), [0]);
        let err = polygon_counts(&[0.0, 0.0, 1e8, 0.0, 0.0, 1.0], 10, 10).unwrap_err();
        assert_eq!(err.points, 1_000_000_008);
        assert_eq!(
            err.to_string(),
            "polygon boundary needs 1000000008 points at 5x upsampling, more than 134217728"
        );
    }

    #[test]
    fn c_int_truncates_like_x86() {
        assert_eq!(c_int(2.9), 2);
        assert_eq!(c_int(-2.9), -2);
        assert_eq!(c_int(2147483647.5), i32::MAX);
        assert_eq!(c_int(-2147483648.5), i32::MIN);
        assert_eq!(c_int(2147483648.0), i32::MIN);
        assert_eq!(c_int(-2147483649.0), i32::MIN);
        assert_eq!(c_int(f64::NAN), i32::MIN);
        assert_eq!(c_int(f64::INFINITY), i32::MIN);
    }
}
