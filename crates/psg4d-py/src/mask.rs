//! `psg4d.mask`: pycocotools' `mask` module with the same signatures and
//! the same results — `encode`, `decode`, `area`, `toBbox`, `iou`, `merge`,
//! `frPyObjects` — for compressed RLE dicts `{'size': [h, w], 'counts': b'...'}`
//! and Fortran-ordered `uint8` arrays.
//!
//! The arithmetic is a line-by-line port of pycocotools 2.0.11's
//! `maskApi.c` (32-bit unsigned counters, its bounding-box rule, the
//! bounding-box pre-filter of `rleIou`, the polygon rasteriser), so strings,
//! areas, boxes and IoUs are bit-identical. Strings are parsed by
//! `psg4d_core::Rle::from_coco_string`, which refuses what pycocotools
//! would read as garbage (characters outside the code, run lengths that do
//! not cover `h × w`): those raise `psg4d.Psg4dValueError`.

use crate::value_error;
use numpy::npyffi::NPY_ORDER;
use numpy::{
    PyArray1, PyArray2, PyArray3, PyArrayDescrMethods, PyArrayMethods, PyUntypedArray,
    PyUntypedArrayMethods,
};
use psg4d_core::Rle;
use pyo3::exceptions::{PyAssertionError, PyException, PyTypeError};
use pyo3::prelude::*;
use pyo3::sync::PyOnceLock;
use pyo3::types::{PyBytes, PyDict, PyList, PyString};
use rayon::prelude::*;

// ---------------------------------------------------------------------------
// The port of maskApi.c (no Python types below this line until `bindings`).
// ---------------------------------------------------------------------------

/// `rleEncode` for one mask: runs of equal bytes, zeros first. Like the C
/// code it starts a new run whenever the byte value changes, so only 0/1
/// (or 0/255) masks give meaningful RLEs.
fn encode_counts(t: &[u8]) -> Vec<u32> {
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

/// `rleToString`: pycocotools' 6-bit code with the delta rule.
fn to_string(cnts: &[u32]) -> Vec<u8> {
    let mut s = Vec::with_capacity(cnts.len() * 2);
    for i in 0..cnts.len() {
        let mut x = cnts[i] as i64;
        if i > 2 {
            x -= cnts[i - 2] as i64;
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

/// `rleArea` (a 32-bit unsigned sum, as in C).
fn area(cnts: &[u32]) -> u32 {
    cnts.iter()
        .skip(1)
        .step_by(2)
        .fold(0u32, |a, &c| a.wrapping_add(c))
}

/// `rleToBbox` of pycocotools 2.0.11: `[x, y, w, h]`.
fn bbox(h: u32, w: u32, cnts: &[u32]) -> [f64; 4] {
    let m = cnts.len() / 2 * 2;
    if m == 0 {
        return [0.0; 4];
    }
    let (mut xs, mut ys, mut xe, mut ye) = (w, h, 0u32, 0u32);
    let mut cc = 0u32;
    for (j, &run) in cnts.iter().enumerate().take(m) {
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

/// `bbIou` for the column of ground truth `g` (`o[d]` for every detection).
fn bb_iou_column(dt: &[[f64; 4]], gt: [f64; 4], crowd: bool, o: &mut [f64]) {
    let ga = gt[2] * gt[3];
    for (d, out) in dt.iter().zip(o.iter_mut()) {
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

/// A mask ready for many IoUs: its runs of ones as half-open column-major
/// pixel ranges, its area and its box.
struct Prepared<'a> {
    rle: &'a Rle,
    ones: Vec<(u64, u64)>,
    area: u32,
    bbox: [f64; 4],
}

impl<'a> Prepared<'a> {
    fn new(rle: &'a Rle) -> Self {
        Prepared {
            rle,
            ones: rle.ones().collect(),
            area: area(rle.counts()),
            bbox: bbox(rle.height(), rle.width(), rle.counts()),
        }
    }
}

/// Pixels set in both masks: the overlap of two sorted lists of ranges,
/// starting where both have begun and stopping where either has ended.
/// `rleIou`'s walk counts the same pixels (its union is `|a| + |b| - |a ∩ b|`).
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

/// `rleIou` for the column of ground truth `g`: the box pre-filter, -1 for
/// masks of different sizes whose boxes overlap, crowd = intersection over
/// the detection's area. Counters are 32-bit unsigned, as in C.
fn rle_iou_column(
    dt: &[Prepared],
    dt_boxes: &[[f64; 4]],
    gt: &Prepared,
    crowd: bool,
    o: &mut [f64],
) {
    bb_iou_column(dt_boxes, gt.bbox, crowd, o);
    for (d, out) in dt.iter().zip(o.iter_mut()) {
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

/// `rleMerge`: union (or intersection) of all masks, `(h, w, counts)`; the
/// empty `0 × 0` RLE for no masks or masks of different sizes, as the C code.
fn merge_counts(rs: &[Rle], intersect: bool) -> (u32, u32, Vec<u32>) {
    let Some(first) = rs.first() else {
        return (0, 0, Vec::new());
    };
    let (h, w) = (first.height(), first.width());
    let mut cnts = first.counts().to_vec();
    for b in &rs[1..] {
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

/// C's `(int)x` on x86-64 (`cvttsd2si`): truncation, and `INT_MIN` for NaN
/// and values out of range.
fn c_int(x: f64) -> i32 {
    if x.is_nan() || x >= 2147483648.0 || x <= -2147483649.0 {
        i32::MIN
    } else {
        // SAFETY: x is finite and truncates into the i32 range (checked above).
        unsafe { x.to_int_unchecked::<i32>() }
    }
}

/// Polygons whose upsampled boundary would need more points than this are
/// refused (the C code would try to allocate them).
const MAX_POLY_POINTS: u64 = 1 << 27;

/// `rleFrPoly`: the polygon `xy` (x0, y0, x1, y1, ...) rasterised into an
/// `h × w` RLE exactly as pycocotools does (5× upsampled boundary, points on
/// the y-boundary, downsampled).
fn poly_counts(xy: &[f64], h: u32, w: u32) -> Result<Vec<u32>, String> {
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
    if m > MAX_POLY_POINTS {
        return Err(format!(
            "frPyObjects: polygon boundary needs {m} points at 5x upsampling, more than {MAX_POLY_POINTS}"
        ));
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

/// `rleFrBbox` for one box `[x, y, w, h]`.
fn bbox_counts(bb: [f64; 4], h: u32, w: u32) -> Result<Vec<u32>, String> {
    let (xs, ys) = (bb[0], bb[1]);
    let (xe, ye) = (xs + bb[2], ys + bb[3]);
    poly_counts(&[xs, ys, xs, ye, xe, ye, xe, ys], h, w)
}

// ---------------------------------------------------------------------------
// Bindings: the Python-level behaviour of pycocotools' mask.py and _mask.pyx.
// ---------------------------------------------------------------------------

static NUMPY: PyOnceLock<Py<PyModule>> = PyOnceLock::new();

fn numpy(py: Python<'_>) -> PyResult<&Bound<'_, PyModule>> {
    NUMPY
        .get_or_try_init(py, || Ok::<_, PyErr>(py.import("numpy")?.unbind()))
        .map(|m| m.bind(py))
}

/// `numpy.<name>` (a dtype), looked up once.
fn np_type<'py>(py: Python<'py>, name: &'static str) -> PyResult<Bound<'py, PyAny>> {
    static TYPES: PyOnceLock<Py<PyDict>> = PyOnceLock::new();
    let cache = TYPES
        .get_or_try_init(py, || Ok::<_, PyErr>(PyDict::new(py).unbind()))?
        .bind(py);
    if let Some(t) = cache.get_item(name)? {
        return Ok(t);
    }
    let t = numpy(py)?.getattr(name)?;
    cache.set_item(name, &t)?;
    Ok(t)
}

fn type_name(obj: &Bound<'_, PyAny>) -> String {
    obj.get_type()
        .name()
        .map(|n| n.to_string())
        .unwrap_or_else(|_| "?".into())
}

/// One compressed RLE dict (`_frString` of one object): `counts` as `str`
/// or `bytes`, `size` as `[h, w]`.
fn parse_rle(obj: &Bound<'_, PyAny>) -> PyResult<Rle> {
    let counts = obj.get_item("counts")?;
    let size = obj.get_item("size")?;
    let h: u32 = size.get_item(0)?.extract()?;
    let w: u32 = size.get_item(1)?.extract()?;
    let parsed = if let Ok(s) = counts.cast::<PyString>() {
        Rle::from_coco_string(h, w, &s.to_cow()?)
    } else if let Ok(b) = counts.cast::<PyBytes>() {
        let bytes = b.as_bytes();
        match std::str::from_utf8(bytes) {
            Ok(s) => Rle::from_coco_string(h, w, s),
            Err(_) => Rle::from_coco_string(h, w, &String::from_utf8_lossy(bytes)),
        }
    } else {
        return Err(PyTypeError::new_err(format!(
            "Expected bytes, got {}",
            type_name(&counts)
        )));
    };
    parsed.map_err(|e| value_error(format!("RLE counts: {e}")))
}

fn parse_list(objs: &Bound<'_, PyAny>) -> PyResult<Vec<Rle>> {
    let mut out = Vec::with_capacity(objs.len().unwrap_or(0));
    for obj in objs.try_iter()? {
        out.push(parse_rle(&obj?)?);
    }
    Ok(out)
}

/// `{'size': [h, w], 'counts': b'...'}` as `_toString` builds it.
fn rle_dict<'py>(py: Python<'py>, h: u32, w: u32, cnts: &[u32]) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("size", PyList::new(py, [h, w])?)?;
    d.set_item("counts", PyBytes::new(py, &to_string(cnts)))?;
    Ok(d)
}

/// `_mask.encode` of an `h × w × n` array.
fn encode3<'py>(py: Python<'py>, mask: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyList>> {
    let arr = mask.cast::<PyUntypedArray>().map_err(|_| {
        PyTypeError::new_err(format!(
            "Argument 'mask' has incorrect type (expected numpy.ndarray, got {})",
            type_name(mask)
        ))
    })?;
    let dtype = arr.dtype();
    let kind = dtype.kind();
    if dtype.itemsize() != 1 || !(kind == b'u' || kind == b'b') {
        return Err(value_error(format!(
            "Buffer dtype mismatch, expected 'uint8_t' but got {}",
            dtype.str()?
        )));
    }
    if arr.ndim() != 3 {
        return Err(value_error(format!(
            "Buffer has wrong number of dimensions (expected 3, got {})",
            arr.ndim()
        )));
    }
    if !arr.is_fortran_contiguous() {
        return Err(value_error("ndarray is not Fortran contiguous"));
    }
    let (h, w, n) = (arr.shape()[0], arr.shape()[1], arr.shape()[2]);
    let (h32, w32): (u32, u32) = (
        h.try_into().map_err(|_| value_error("mask too high"))?,
        w.try_into().map_err(|_| value_error("mask too wide"))?,
    );
    let bytes = if kind == b'b' {
        mask.call_method1("view", ("uint8",))?
    } else {
        mask.clone()
    };
    let bytes = bytes.cast_into::<PyArray3<u8>>()?;
    let ro = bytes.readonly();
    let data = ro
        .as_slice()
        .map_err(|e| value_error(format!("mask: {e}")))?;
    let a = h * w;
    let all: Vec<Vec<u32>> = (0..n)
        .into_par_iter()
        .map(|i| encode_counts(&data[a * i..a * (i + 1)]))
        .collect();
    let out = PyList::empty(py);
    for cnts in &all {
        out.append(rle_dict(py, h32, w32, cnts)?)?;
    }
    Ok(out)
}

/// `encode(bimask)`: `h × w × n` → list of RLE dicts, `h × w` → one dict
/// (anything else gives `None`, as in pycocotools). Arrays must be `uint8`
/// (or `bool`) and Fortran-contiguous.
#[pyfunction]
fn encode<'py>(py: Python<'py>, bimask: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyAny>> {
    let shape = bimask.getattr("shape")?;
    match shape.len()? {
        3 => Ok(encode3(py, bimask)?.into_any()),
        2 => {
            let (h, w): (usize, usize) = shape.extract()?;
            let kwargs = PyDict::new(py);
            kwargs.set_item("order", "F")?;
            let three = bimask.call_method("reshape", ((h, w, 1usize),), Some(&kwargs))?;
            encode3(py, &three)?.get_item(0)
        }
        _ => Ok(py.None().into_bound(py)),
    }
}

/// Column-major bytes of `rles` (all of one size) into `out`.
fn fill_decoded(rles: &[Rle], out: &mut [u8]) {
    let a = rles
        .first()
        .map(|r| r.height() as usize * r.width() as usize)
        .unwrap_or(0);
    for (r, chunk) in rles.iter().zip(out.chunks_mut(a.max(1))) {
        for (s, e) in r.ones() {
            chunk[s as usize..e as usize].fill(1);
        }
    }
}

/// `decode(rleObjs)`: a list gives an `h × w × n` array, one dict an `h × w`
/// array; `uint8` 0/1 in Fortran order.
#[pyfunction]
#[pyo3(signature = (rleObjs))]
#[allow(non_snake_case)]
fn decode<'py>(py: Python<'py>, rleObjs: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyAny>> {
    if rleObjs.is_exact_instance_of::<PyList>() {
        let rles = parse_list(rleObjs)?;
        let Some(first) = rles.first() else {
            return Err(value_error(
                "decode: expected at least one RLE, got an empty list",
            ));
        };
        let (h, w) = (first.height(), first.width());
        if let Some(r) = rles.iter().find(|r| r.size() != first.size()) {
            return Err(value_error(format!(
                "decode: masks differ in size: {:?} vs {:?}",
                first.size(),
                r.size()
            )));
        }
        let arr = PyArray3::<u8>::zeros(py, [h as usize, w as usize, rles.len()], true);
        {
            let mut rw = arr.readwrite();
            let out = rw
                .as_slice_mut()
                .map_err(|e| value_error(format!("decode: {e}")))?;
            fill_decoded(&rles, out);
        }
        Ok(arr.into_any())
    } else {
        let r = parse_rle(rleObjs)?;
        let arr = PyArray2::<u8>::zeros(py, [r.height() as usize, r.width() as usize], true);
        {
            let mut rw = arr.readwrite();
            let out = rw
                .as_slice_mut()
                .map_err(|e| value_error(format!("decode: {e}")))?;
            fill_decoded(std::slice::from_ref(&r), out);
        }
        Ok(arr.into_any())
    }
}

/// `area(rleObjs)`: `uint32` array for a list, a `numpy.uint32` for one dict.
#[pyfunction]
#[pyo3(name = "area", signature = (rleObjs))]
#[allow(non_snake_case)]
fn area_py<'py>(py: Python<'py>, rleObjs: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyAny>> {
    if rleObjs.is_exact_instance_of::<PyList>() {
        let a: Vec<u32> = parse_list(rleObjs)?
            .iter()
            .map(|r| area(r.counts()))
            .collect();
        Ok(PyArray1::from_vec(py, a).into_any())
    } else {
        let a = area(parse_rle(rleObjs)?.counts());
        PyArray1::from_vec(py, vec![a]).get_item(0)
    }
}

/// `toBbox(rleObjs)`: `float64` `n × 4` for a list, `(4,)` for one dict.
#[pyfunction]
#[pyo3(name = "toBbox", signature = (rleObjs))]
#[allow(non_snake_case)]
fn to_bbox<'py>(py: Python<'py>, rleObjs: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyAny>> {
    if rleObjs.is_exact_instance_of::<PyList>() {
        let rles = parse_list(rleObjs)?;
        let flat: Vec<f64> = rles
            .iter()
            .flat_map(|r| bbox(r.height(), r.width(), r.counts()))
            .collect();
        Ok(PyArray1::from_vec(py, flat)
            .reshape([rles.len(), 4])?
            .into_any())
    } else {
        let r = parse_rle(rleObjs)?;
        Ok(PyArray1::from_vec(py, bbox(r.height(), r.width(), r.counts()).to_vec()).into_any())
    }
}

/// `merge(rleObjs, intersect=0)`: one RLE dict, the union (or with a true
/// `intersect`, the intersection) of a list of RLEs. As in pycocotools, an
/// empty list or masks of different sizes give `{'size': [0, 0], 'counts': b''}`.
#[pyfunction]
#[pyo3(signature = (rleObjs, intersect = None))]
#[allow(non_snake_case)]
fn merge<'py>(
    py: Python<'py>,
    rleObjs: &Bound<'py, PyAny>,
    intersect: Option<&Bound<'py, PyAny>>,
) -> PyResult<Bound<'py, PyDict>> {
    let intersect = match intersect {
        Some(v) => v.is_truthy()?,
        None => false,
    };
    let rles = parse_list(rleObjs)?;
    let (h, w, cnts) = py.detach(|| merge_counts(&rles, intersect));
    rle_dict(py, h, w, &cnts)
}

/// What `_preproc` of `iou` turned an argument into.
enum IouInput {
    Empty,
    Rles(Vec<Rle>),
    Boxes(Vec<[f64; 4]>),
}

impl IouInput {
    fn len(&self) -> usize {
        match self {
            IouInput::Empty => 0,
            IouInput::Rles(r) => r.len(),
            IouInput::Boxes(b) => b.len(),
        }
    }
}

/// An `n × 4` array of boxes (anything numpy turns into one) as rows.
fn boxes_from<'py>(py: Python<'py>, obj: &Bound<'py, PyAny>) -> PyResult<Vec<[f64; 4]>> {
    let arr = numpy(py)?.call_method1("ascontiguousarray", (obj, np_type(py, "float64")?))?;
    let arr = arr.cast_into::<numpy::PyArrayDyn<f64>>()?;
    let shape = arr.shape().to_vec();
    let rows =
        match shape.as_slice() {
            [4] => 1,
            [n, 4] => *n,
            _ => return Err(PyException::new_err(
                "numpy ndarray input is only for *bounding boxes* and should have Nx4 dimension",
            )),
        };
    let ro = arr.readonly();
    let data = ro.as_slice().map_err(|e| value_error(format!("{e}")))?;
    Ok((0..rows)
        .map(|i| {
            [
                data[4 * i],
                data[4 * i + 1],
                data[4 * i + 2],
                data[4 * i + 3],
            ]
        })
        .collect())
}

fn is_ndarray(obj: &Bound<'_, PyAny>) -> bool {
    obj.cast::<PyUntypedArray>().is_ok()
}

/// `_preproc` of pycocotools' `iou`.
fn iou_preproc<'py>(py: Python<'py>, objs: &Bound<'py, PyAny>) -> PyResult<IouInput> {
    if objs.len()? == 0 {
        return Ok(IouInput::Empty);
    }
    if is_ndarray(objs) {
        if objs.getattr("ndim")?.extract::<usize>()? != 2 {
            return Err(PyException::new_err(
                "numpy ndarray input is only for *bounding boxes* and should have Nx4 dimension",
            ));
        }
        return Ok(IouInput::Boxes(boxes_from(py, objs)?));
    }
    if objs.is_exact_instance_of::<PyList>() {
        let list = objs.cast::<PyList>()?;
        let mut is_box = true;
        let mut is_rle = true;
        for obj in list.iter() {
            is_box &= obj.len()? == 4 && (obj.is_exact_instance_of::<PyList>() || is_ndarray(&obj));
            is_rle &= obj.is_exact_instance_of::<PyDict>();
        }
        if is_box {
            return Ok(IouInput::Boxes(boxes_from(py, objs)?));
        }
        if is_rle {
            return Ok(IouInput::Rles(parse_list(objs)?));
        }
        return Err(PyException::new_err(
            "list input can be bounding box (Nx4) or RLEs ([RLE])",
        ));
    }
    Err(PyException::new_err(
        "unrecognized type.  The following type: RLEs (rle), np.ndarray (box), and list (box) are supported.",
    ))
}

/// Work per call above which the IoU matrix is computed on all cores.
const PARALLEL_PAIRS: usize = 2048;

/// `iou(dt, gt, iscrowd)`: a `float64` array of shape `(len(dt), len(gt))`
/// (Fortran order), `[]` when either side is empty; RLE lists or `n × 4`
/// boxes; `iscrowd[g]` true scores intersection over the detection's area;
/// -1 for masks of different sizes whose boxes overlap.
#[pyfunction]
#[pyo3(signature = (dt, gt, pyiscrowd))]
fn iou<'py>(
    py: Python<'py>,
    dt: &Bound<'py, PyAny>,
    gt: &Bound<'py, PyAny>,
    pyiscrowd: &Bound<'py, PyAny>,
) -> PyResult<Bound<'py, PyAny>> {
    let crowd_arr = numpy(py)?.call_method1("array", (pyiscrowd, np_type(py, "uint8")?))?;
    let crowd_arr = numpy(py)?
        .call_method1("ascontiguousarray", (crowd_arr,))?
        .cast_into::<numpy::PyArrayDyn<u8>>()?;
    let crowd: Vec<u8> = crowd_arr
        .readonly()
        .as_slice()
        .map_err(|e| value_error(format!("iscrowd: {e}")))?
        .to_vec();
    let dt = iou_preproc(py, dt)?;
    let gt = iou_preproc(py, gt)?;
    let (m, n) = (dt.len(), gt.len());
    if pyiscrowd.len()? != n {
        return Err(PyAssertionError::new_err(
            "iou(iscrowd=) must have the same length as gt",
        ));
    }
    if m == 0 || n == 0 {
        return Ok(PyList::empty(py).into_any());
    }
    let mut o = vec![0.0f64; m * n];
    match (&dt, &gt) {
        (IouInput::Rles(d), IouInput::Rles(g)) => py.detach(|| {
            let d: Vec<Prepared> = d.iter().map(Prepared::new).collect();
            let g: Vec<Prepared> = g.iter().map(Prepared::new).collect();
            let db: Vec<[f64; 4]> = d.iter().map(|p| p.bbox).collect();
            let column = |(j, col): (usize, &mut [f64])| {
                let c = crowd.get(j).is_some_and(|&c| c != 0);
                rle_iou_column(&d, &db, &g[j], c, col);
            };
            if m * n >= PARALLEL_PAIRS {
                o.par_chunks_mut(m).enumerate().for_each(column);
            } else {
                o.chunks_mut(m).enumerate().for_each(column);
            }
        }),
        (IouInput::Boxes(d), IouInput::Boxes(g)) => {
            for (j, col) in o.chunks_mut(m).enumerate() {
                bb_iou_column(d, g[j], crowd.get(j).is_some_and(|&c| c != 0), col);
            }
        }
        _ => {
            return Err(PyException::new_err(
                "The dt and gt should have the same data type, either RLEs, list or np.ndarray",
            ))
        }
    }
    Ok(PyArray1::from_vec(py, o)
        .reshape_with_order([m, n], NPY_ORDER::NPY_FORTRANORDER)?
        .into_any())
}

/// One RLE dict per row of an `n × 4` box array.
fn fr_bbox<'py>(
    py: Python<'py>,
    bb: &Bound<'py, PyAny>,
    h: u32,
    w: u32,
) -> PyResult<Bound<'py, PyList>> {
    let arr = numpy(py)?.call_method1("asarray", (bb, np_type(py, "float64")?))?;
    if arr.getattr("ndim")?.extract::<usize>()? != 2 {
        return Err(value_error(
            "frPyObjects: boxes must be an n x 4 array of [x, y, w, h]",
        ));
    }
    let rows = boxes_from(py, &arr)?;
    let out = PyList::empty(py);
    for b in rows {
        let cnts = bbox_counts(b, h, w).map_err(value_error)?;
        out.append(rle_dict(py, h, w, &cnts)?)?;
    }
    Ok(out)
}

/// One RLE dict per polygon `[x0, y0, x1, y1, ...]`.
fn fr_poly<'py>(
    py: Python<'py>,
    polys: &Bound<'py, PyAny>,
    h: u32,
    w: u32,
) -> PyResult<Bound<'py, PyList>> {
    let out = PyList::empty(py);
    for p in polys.try_iter()? {
        let arr = numpy(py)?.call_method1("ascontiguousarray", (p?, np_type(py, "float64")?))?;
        let arr = arr.cast_into::<numpy::PyArrayDyn<f64>>()?;
        if arr.ndim() != 1 {
            return Err(value_error(format!(
                "Buffer has wrong number of dimensions (expected 1, got {})",
                arr.ndim()
            )));
        }
        let ro = arr.readonly();
        let xy = ro.as_slice().map_err(|e| value_error(format!("{e}")))?;
        let cnts = poly_counts(xy, h, w).map_err(value_error)?;
        out.append(rle_dict(py, h, w, &cnts)?)?;
    }
    Ok(out)
}

/// Uncompressed RLEs (`counts` a list of run lengths) compressed; the size
/// comes from each object, as in pycocotools.
fn fr_uncompressed<'py>(py: Python<'py>, objs: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyList>> {
    let out = PyList::empty(py);
    for obj in objs.try_iter()? {
        let obj = obj?;
        let arr =
            numpy(py)?.call_method1("array", (obj.get_item("counts")?, np_type(py, "uint32")?))?;
        let arr = arr.cast_into::<numpy::PyArrayDyn<u32>>()?;
        if arr.ndim() != 1 {
            return Err(value_error(format!(
                "Buffer has wrong number of dimensions (expected 1, got {})",
                arr.ndim()
            )));
        }
        let ro = arr.readonly();
        let cnts = ro.as_slice().map_err(|e| value_error(format!("{e}")))?;
        let size = obj.get_item("size")?;
        let (rh, rw): (u32, u32) = (size.get_item(0)?.extract()?, size.get_item(1)?.extract()?);
        out.append(rle_dict(py, rh, rw, cnts)?)?;
    }
    Ok(out)
}

/// `frPyObjects(pyobj, h, w)`: boxes (`n × 4` array or list of `[x, y, w, h]`),
/// polygons (list of `[x0, y0, ...]`) or uncompressed RLEs (dict or list of
/// dicts with a `counts` list) to compressed RLE dicts, dispatched exactly
/// as pycocotools does. Unlike pycocotools, boxes may also be given as lists.
#[pyfunction]
#[pyo3(name = "frPyObjects", signature = (pyobj, h, w))]
fn fr_py_objects<'py>(
    py: Python<'py>,
    pyobj: &Bound<'py, PyAny>,
    h: u32,
    w: u32,
) -> PyResult<Bound<'py, PyAny>> {
    let has_rle_keys = |o: &Bound<'py, PyAny>| -> PyResult<bool> {
        Ok(o.contains("counts")? && o.contains("size")?)
    };
    if is_ndarray(pyobj) {
        return Ok(fr_bbox(py, pyobj, h, w)?.into_any());
    }
    if pyobj.is_exact_instance_of::<PyList>() {
        let first = pyobj.get_item(0)?;
        let n0 = first.len()?;
        if n0 == 4 {
            return Ok(fr_bbox(py, pyobj, h, w)?.into_any());
        }
        if n0 > 4 {
            return Ok(fr_poly(py, pyobj, h, w)?.into_any());
        }
        if first.is_exact_instance_of::<PyDict>() && has_rle_keys(&first)? {
            return Ok(fr_uncompressed(py, pyobj)?.into_any());
        }
        let n = pyobj.len()?;
        if n == 4 {
            let one = PyList::new(py, [pyobj])?;
            return fr_bbox(py, &one, h, w)?.get_item(0);
        }
        if n > 4 {
            let one = PyList::new(py, [pyobj])?;
            return fr_poly(py, &one, h, w)?.get_item(0);
        }
    }
    if pyobj.is_exact_instance_of::<PyDict>() && has_rle_keys(pyobj)? {
        let one = PyList::new(py, [pyobj])?;
        return fr_uncompressed(py, &one)?.get_item(0);
    }
    Err(PyException::new_err("input type is not supported."))
}

pub(crate) fn register(parent: &Bound<'_, PyModule>) -> PyResult<()> {
    let py = parent.py();
    let m = PyModule::new(py, "mask")?;
    m.add_function(wrap_pyfunction!(encode, &m)?)?;
    m.add_function(wrap_pyfunction!(decode, &m)?)?;
    m.add_function(wrap_pyfunction!(area_py, &m)?)?;
    m.add_function(wrap_pyfunction!(to_bbox, &m)?)?;
    m.add_function(wrap_pyfunction!(iou, &m)?)?;
    m.add_function(wrap_pyfunction!(merge, &m)?)?;
    m.add_function(wrap_pyfunction!(fr_py_objects, &m)?)?;
    parent.add_submodule(&m)?;
    Ok(())
}
