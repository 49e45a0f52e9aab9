//! `psg4d.mask`: pycocotools' `mask` module with the same signatures and
//! the same results — `encode`, `decode`, `area`, `toBbox`, `iou`, `merge`,
//! `frPyObjects` — for compressed RLE dicts `{'size': [h, w], 'counts': b'...'}`
//! and Fortran-ordered `uint8` arrays.
//!
//! This file only converts Python and numpy objects; the arithmetic, a port
//! of pycocotools 2.0.11's `maskApi.c` (32-bit unsigned counters, its
//! bounding-box rule, the bounding-box pre-filter of `rleIou`, the polygon
//! rasteriser), is `psg4d_core::rle::coco`, so strings, areas, boxes and
//! IoUs are bit-identical. Strings are parsed by
//! `psg4d_core::Rle::from_coco_string`, which refuses what pycocotools
//! would read as garbage (characters outside the code, run lengths that do
//! not cover `h × w`): those raise `psg4d.Psg4dValueError`.

use crate::value_error;
use numpy::npyffi::NPY_ORDER;
use numpy::{
    PyArray1, PyArray2, PyArray3, PyArrayDescrMethods, PyArrayMethods, PyUntypedArray,
    PyUntypedArrayMethods,
};
use psg4d_core::rle::coco::{self, PreparedRle};
use psg4d_core::Rle;
use pyo3::exceptions::{PyAssertionError, PyException, PyTypeError};
use pyo3::prelude::*;
use pyo3::sync::PyOnceLock;
use pyo3::types::{PyBytes, PyDict, PyList, PyString};
use rayon::prelude::*;

// The Python-level behaviour of pycocotools' mask.py and _mask.pyx.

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
    d.set_item("counts", PyBytes::new(py, &coco::counts_string(cnts)))?;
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
        .map(|i| coco::encode_counts(&data[a * i..a * (i + 1)]))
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
            coco::decode_into(&rles, out);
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
            coco::decode_into(std::slice::from_ref(&r), out);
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
            .map(|r| coco::area(r.counts()))
            .collect();
        Ok(PyArray1::from_vec(py, a).into_any())
    } else {
        let a = coco::area(parse_rle(rleObjs)?.counts());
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
            .flat_map(|r| coco::bbox(r.height(), r.width(), r.counts()))
            .collect();
        Ok(PyArray1::from_vec(py, flat)
            .reshape([rles.len(), 4])?
            .into_any())
    } else {
        let r = parse_rle(rleObjs)?;
        let bb = coco::bbox(r.height(), r.width(), r.counts());
        Ok(PyArray1::from_vec(py, bb.to_vec()).into_any())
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
    let (h, w, cnts) = py.detach(|| coco::merge(&rles, intersect));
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
            let d: Vec<PreparedRle> = d.iter().map(PreparedRle::new).collect();
            let g: Vec<PreparedRle> = g.iter().map(PreparedRle::new).collect();
            let db: Vec<[f64; 4]> = d.iter().map(PreparedRle::bbox).collect();
            let column = |(j, col): (usize, &mut [f64])| {
                let c = crowd.get(j).is_some_and(|&c| c != 0);
                coco::rle_iou_column(&d, &db, &g[j], c, col);
            };
            if m * n >= PARALLEL_PAIRS {
                o.par_chunks_mut(m).enumerate().for_each(column);
            } else {
                o.chunks_mut(m).enumerate().for_each(column);
            }
        }),
        (IouInput::Boxes(d), IouInput::Boxes(g)) => {
            for (j, col) in o.chunks_mut(m).enumerate() {
                coco::box_iou_column(d, g[j], crowd.get(j).is_some_and(|&c| c != 0), col);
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

/// A polygon or box too large to rasterise, as `frPyObjects` reports it.
fn fr_error(e: coco::PolygonTooLarge) -> PyErr {
    value_error(format!("frPyObjects: {e}"))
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
        let cnts = coco::box_counts(b, h, w).map_err(fr_error)?;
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
        let cnts = coco::polygon_counts(xy, h, w).map_err(fr_error)?;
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
