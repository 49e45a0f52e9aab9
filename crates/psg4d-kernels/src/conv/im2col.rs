//! The column matrix of a tile of output rows (im2col) and its way back
//! to the input's shape (col2im).

use super::{Float, Geom};

/// The column matrix of output rows `y0..y1` of one image `x` (`cin×h×w`)
/// into `col` (`ckk × (y1 − y0)·ow`).
pub(super) fn im2col_rows<T: Float>(x: &[T], g: &Geom, (y0, y1): (usize, usize), col: &mut [T]) {
    let rows = g.kh * g.kw * (y1 - y0) * g.ow;
    for (c, dst) in col[..g.cin * rows].chunks_mut(rows).enumerate() {
        im2col_channel(x, g, c, (y0, y1), dst);
    }
}

/// Input channel `c`'s `kh·kw` rows of the column matrix, for output rows
/// `y0..y1`.
pub(super) fn im2col_channel<T: Float>(
    x: &[T],
    g: &Geom,
    c: usize,
    (y0, y1): (usize, usize),
    rows: &mut [T],
) {
    let (n, s) = ((y1 - y0) * g.ow, g.p.stride);
    let plane = &x[c * g.h * g.w..(c + 1) * g.h * g.w];
    // Splitting rows by phase pays when several taps read each phase row.
    if s > 1 && g.kw > s {
        return im2col_channel_strided(plane, g, (y0, y1), rows);
    }
    for ki in 0..g.kh {
        let (ylo, yhi, iy0) = g.span(ki, g.h, g.oh);
        let (lo, hi) = (ylo.clamp(y0, y1), yhi.clamp(y0, y1));
        for kj in 0..g.kw {
            let (xlo, xhi, x0) = g.span(kj, g.w, g.ow);
            let row = (ki * g.kw + kj) * n;
            let dst = &mut rows[row..row + n];
            dst[..(lo - y0) * g.ow].fill(T::default());
            dst[(hi - y0) * g.ow..].fill(T::default());
            for oy in lo..hi {
                let iy = iy0 + (oy - ylo) * s;
                let d = &mut dst[(oy - y0) * g.ow..(oy - y0 + 1) * g.ow];
                let src = &plane[iy * g.w..(iy + 1) * g.w];
                d[..xlo].fill(T::default());
                d[xhi..].fill(T::default());
                if s == 1 {
                    d[xlo..xhi].copy_from_slice(&src[x0..x0 + (xhi - xlo)]);
                } else {
                    for (v, &x) in d[xlo..xhi].iter_mut().zip(src[x0..].iter().step_by(s)) {
                        *v = x;
                    }
                }
            }
        }
    }
}

/// [`im2col_channel`] for a stride `s > 1`: the input rows the tile reads
/// are first split by column phase (`x mod s`), so that every tap's row
/// is a contiguous copy instead of a gather of every `s`-th element.
pub(super) fn im2col_channel_strided<T: Float>(
    plane: &[T],
    g: &Geom,
    (y0, y1): (usize, usize),
    rows: &mut [T],
) {
    let (n, s) = ((y1 - y0) * g.ow, g.p.stride);
    // Input rows read by output rows y0..y1 over all kernel rows.
    let first = (y0 * s).saturating_sub(g.p.padding).min(g.h);
    let last = ((y1 - 1) * s + (g.kh - 1) * g.p.dilation + 1)
        .saturating_sub(g.p.padding)
        .min(g.h);
    let wq = g.w.div_ceil(s);
    let mut phases = vec![T::default(); (last - first) * s * wq];
    for (iy, dst) in (first..last).zip(phases.chunks_exact_mut(s * wq)) {
        let src = &plane[iy * g.w..(iy + 1) * g.w];
        for (r, ph) in dst.chunks_exact_mut(wq).enumerate() {
            for (d, &v) in ph.iter_mut().zip(src.iter().skip(r).step_by(s)) {
                *d = v;
            }
        }
    }
    for ki in 0..g.kh {
        let (ylo, yhi, iy0) = g.span(ki, g.h, g.oh);
        let (lo, hi) = (ylo.clamp(y0, y1), yhi.clamp(y0, y1));
        for kj in 0..g.kw {
            let (xlo, xhi, x0) = g.span(kj, g.w, g.ow);
            let (r, j0) = (x0 % s, x0 / s);
            let row = (ki * g.kw + kj) * n;
            let dst = &mut rows[row..row + n];
            dst[..(lo - y0) * g.ow].fill(T::default());
            dst[(hi - y0) * g.ow..].fill(T::default());
            for oy in lo..hi {
                let iy = iy0 + (oy - ylo) * s;
                let d = &mut dst[(oy - y0) * g.ow..(oy - y0 + 1) * g.ow];
                let ph = &phases[((iy - first) * s + r) * wq..][..wq];
                d[..xlo].fill(T::default());
                d[xhi..].fill(T::default());
                d[xlo..xhi].copy_from_slice(&ph[j0..j0 + (xhi - xlo)]);
            }
        }
    }
}

/// Adds the column block of output rows `y0..y1` (`ckk × (y1 − y0)·ow`)
/// back into `dx` (one image, `cin×h×w`).
pub(super) fn col2im_rows<T: Float>(col: &[T], g: &Geom, (y0, y1): (usize, usize), dx: &mut [T]) {
    let (n, s) = ((y1 - y0) * g.ow, g.p.stride);
    for c in 0..g.cin {
        let plane = &mut dx[c * g.h * g.w..(c + 1) * g.h * g.w];
        for ki in 0..g.kh {
            let (ylo, yhi, iy0) = g.span(ki, g.h, g.oh);
            let (lo, hi) = (ylo.clamp(y0, y1), yhi.clamp(y0, y1));
            for kj in 0..g.kw {
                let (xlo, xhi, x0) = g.span(kj, g.w, g.ow);
                let row = ((c * g.kh + ki) * g.kw + kj) * n;
                let src = &col[row..row + n];
                for oy in lo..hi {
                    let iy = iy0 + (oy - ylo) * s;
                    let r = (oy - y0) * g.ow;
                    let sr = &src[r + xlo..r + xhi];
                    let d = &mut plane[iy * g.w + x0..(iy + 1) * g.w];
                    if s == 1 {
                        // Contiguous: a plain zip, which vectorises.
                        for (v, &x) in d[..sr.len()].iter_mut().zip(sr) {
                            *v += x;
                        }
                    } else {
                        for (v, &x) in d.iter_mut().step_by(s).zip(sr) {
                            *v += x;
                        }
                    }
                }
            }
        }
    }
}
