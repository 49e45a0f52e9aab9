//! `psg4d.Dataset` and `psg4d.Video`: any supported layout, opened with
//! `psg4d_data::open_dataset_with` as the CLI does, frames read lazily as
//! numpy arrays (`rgb` uint8 `h × w × 3`, `depth` float32 metres `h × w`,
//! `panoptic` uint32 entity ids `h × w`).

use crate::{data_error, value_error};
use numpy::{PyArray1, PyArrayMethods};
use psg4d_data::{open_dataset_with, Dataset, Layout, ReadOptions, Video};
use pyo3::exceptions::{PyIndexError, PyKeyError, PyTypeError};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyString, PyTuple};
use std::path::PathBuf;
use std::sync::{Arc, OnceLock};

/// Any serialisable value as Python objects (through JSON, so the shapes
/// are exactly the files' and the CLI's).
pub(crate) fn to_py<'py>(
    py: Python<'py>,
    value: &impl serde::Serialize,
) -> PyResult<Bound<'py, PyAny>> {
    let text = serde_json::to_string(value).map_err(|e| value_error(e.to_string()))?;
    py.import("json")?.call_method1("loads", (text,))
}

fn layout_name(l: Layout) -> &'static str {
    match l {
        Layout::Native => "native",
        Layout::Gta => "gta",
        Layout::Hoi => "hoi",
    }
}

/// A dataset in any supported layout (native `dataset.json`, PSG4D-GTA
/// `sailvos3d.json`, PSG4D-HOI `psg4d_hoi.json`). `len(ds)` videos;
/// `ds[i]` or `ds["video_id"]` opens a `Video`.
#[pyclass(module = "psg4d", name = "Dataset", frozen)]
pub(crate) struct PyDataset {
    ds: Arc<dyn Dataset>,
    ids: Vec<String>,
    path: PathBuf,
    lenient: bool,
}

#[pymethods]
impl PyDataset {
    #[new]
    #[pyo3(signature = (path, lenient = false))]
    fn new(py: Python<'_>, path: PathBuf, lenient: bool) -> PyResult<Self> {
        let ds = py
            .detach(|| open_dataset_with(&path, None, ReadOptions { lenient }))
            .map_err(data_error)?;
        let ids = ds.video_ids();
        Ok(PyDataset {
            ds: Arc::from(ds),
            ids,
            path,
            lenient,
        })
    }

    fn __len__(&self) -> usize {
        self.ids.len()
    }

    /// Video ids, in annotation order.
    #[getter]
    fn video_ids(&self) -> Vec<String> {
        self.ids.clone()
    }

    /// "native", "gta" or "hoi".
    #[getter]
    fn layout(&self) -> &'static str {
        layout_name(self.ds.layout())
    }

    /// The dataset folder.
    #[getter]
    fn root(&self) -> PathBuf {
        self.ds.root().to_path_buf()
    }

    /// The vocabulary of the annotation file, as the scene-graph JSON writes it.
    #[getter]
    fn vocabulary<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        to_py(py, self.ds.vocabulary())
    }

    /// Split name -> video ids.
    #[getter]
    fn splits<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        to_py(py, self.ds.splits())
    }

    /// What the reader found or decided (layout variants), as `note:` lines.
    #[getter]
    fn notes(&self) -> Vec<String> {
        self.ds.notes()
    }

    /// What lenient reading skipped so far, as the CLI's report lines.
    #[getter]
    fn skipped(&self) -> Vec<String> {
        psg4d_data::lenient::summary(&self.ds.skipped())
    }

    fn __contains__(&self, id: &str) -> bool {
        self.ids.iter().any(|v| v == id)
    }

    /// `ds[i]` (negative from the end) or `ds["video_id"]`: a `Video`.
    fn __getitem__(&self, py: Python<'_>, key: &Bound<'_, PyAny>) -> PyResult<PyVideo> {
        let id = if let Ok(s) = key.cast::<PyString>() {
            let id = s.to_cow()?.into_owned();
            if !self.__contains__(&id) {
                return Err(PyKeyError::new_err(id));
            }
            id
        } else if let Ok(i) = key.extract::<i64>() {
            let n = self.ids.len() as i64;
            let j = if i < 0 { i + n } else { i };
            if j < 0 || j >= n {
                return Err(PyIndexError::new_err(format!(
                    "video index {i} out of range for a dataset of {n} videos"
                )));
            }
            self.ids[j as usize].clone()
        } else {
            return Err(PyTypeError::new_err(
                "dataset index: expected an int or a video id (str)",
            ));
        };
        self.open(py, id)
    }

    /// Opens the video with this id.
    fn video(&self, py: Python<'_>, id: String) -> PyResult<PyVideo> {
        if !self.__contains__(&id) {
            return Err(PyKeyError::new_err(id));
        }
        self.open(py, id)
    }

    /// The ground-truth scene graph of a video as a dict (the native JSON
    /// schema). With `tubes=False` entities carry empty tubes and no frame
    /// file is read.
    #[pyo3(signature = (id, tubes = true))]
    fn scene_graph<'py>(
        &self,
        py: Python<'py>,
        id: String,
        tubes: bool,
    ) -> PyResult<Bound<'py, PyAny>> {
        let ds = self.ds.clone();
        let g = py
            .detach(|| ds.scene_graph(&id, tubes))
            .map_err(data_error)?;
        to_py(py, &g)
    }

    fn __reduce__<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyTuple>> {
        let cls = py.get_type::<PyDataset>();
        (cls, (self.path.clone(), self.lenient)).into_pyobject(py)
    }

    fn __repr__(&self) -> String {
        format!(
            "psg4d.Dataset({:?}, layout={:?}, videos={})",
            self.path.display().to_string(),
            layout_name(self.ds.layout()),
            self.ids.len()
        )
    }
}

impl PyDataset {
    fn open(&self, py: Python<'_>, id: String) -> PyResult<PyVideo> {
        let ds = self.ds.clone();
        let v = py.detach(|| ds.video(&id)).map_err(data_error)?;
        Ok(PyVideo {
            ds: self.ds.clone(),
            video: Arc::from(v),
            graph: OnceLock::new(),
        })
    }
}

/// One RGB-D video with lazy frames: `len(video)` frames, `video.frame(t)`
/// or `video[t]` a dict of numpy arrays, `video.scene_graph` its ground truth.
#[pyclass(module = "psg4d", name = "Video", frozen)]
pub(crate) struct PyVideo {
    ds: Arc<dyn Dataset>,
    video: Arc<dyn Video>,
    graph: OnceLock<psg4d_core::SceneGraph4D>,
}

impl PyVideo {
    fn check(&self, t: i64) -> PyResult<u32> {
        let n = self.video.num_frames() as i64;
        if t < 0 || t >= n {
            return Err(PyIndexError::new_err(format!(
                "frame {t} out of range for video {} of {n} frames",
                self.video.id()
            )));
        }
        Ok(t as u32)
    }

    fn shape(&self) -> (usize, usize) {
        let (h, w) = self.video.size();
        (h as usize, w as usize)
    }
}

fn rgb_array<'py>(
    py: Python<'py>,
    img: psg4d_data::frame::RgbImage,
) -> PyResult<Bound<'py, PyAny>> {
    let (w, h) = img.dimensions();
    Ok(PyArray1::from_vec(py, img.into_raw())
        .reshape([h as usize, w as usize, 3])?
        .into_any())
}

fn camera_dict<'py>(py: Python<'py>, cam: &psg4d_data::Camera) -> PyResult<Bound<'py, PyAny>> {
    let d = PyDict::new(py);
    d.set_item("intrinsics", to_py(py, &cam.intrinsics)?)?;
    let flat: Vec<f64> = cam.camera_to_world.iter().flatten().copied().collect();
    d.set_item(
        "camera_to_world",
        PyArray1::from_vec(py, flat).reshape([4, 4])?,
    )?;
    Ok(d.into_any())
}

#[pymethods]
impl PyVideo {
    /// The video's id in its dataset.
    #[getter]
    fn id(&self) -> String {
        self.video.id().to_string()
    }

    /// Number of frames.
    #[getter]
    fn num_frames(&self) -> u32 {
        self.video.num_frames()
    }

    /// Frame height in pixels.
    #[getter]
    fn height(&self) -> u32 {
        self.video.size().0
    }

    /// Frame width in pixels.
    #[getter]
    fn width(&self) -> u32 {
        self.video.size().1
    }

    /// Frames per second, when the layout records it.
    #[getter]
    fn fps(&self) -> Option<f64> {
        self.video.fps()
    }

    fn __len__(&self) -> usize {
        self.video.num_frames() as usize
    }

    /// 8-bit RGB of frame `t`, `uint8` `h × w × 3`.
    fn rgb<'py>(&self, py: Python<'py>, t: i64) -> PyResult<Bound<'py, PyAny>> {
        let t = self.check(t)?;
        let v = self.video.clone();
        let img = py.detach(|| v.rgb(t)).map_err(data_error)?;
        rgb_array(py, img)
    }

    /// Metric depth of frame `t`, `float32` metres `h × w` (0 = missing).
    fn depth<'py>(&self, py: Python<'py>, t: i64) -> PyResult<Bound<'py, PyAny>> {
        let t = self.check(t)?;
        let v = self.video.clone();
        let d = py.detach(|| v.depth(t)).map_err(data_error)?;
        Ok(PyArray1::from_vec(py, d.metres)
            .reshape([d.height as usize, d.width as usize])?
            .into_any())
    }

    /// Entity id per pixel of frame `t`, `uint32` `h × w` (0 = void).
    fn panoptic<'py>(&self, py: Python<'py>, t: i64) -> PyResult<Bound<'py, PyAny>> {
        let t = self.check(t)?;
        let v = self.video.clone();
        let p = py.detach(|| v.panoptic(t)).map_err(data_error)?;
        Ok(PyArray1::from_vec(py, p.ids)
            .reshape([p.height as usize, p.width as usize])?
            .into_any())
    }

    /// Camera of frame `t`: `intrinsics` (fx, fy, cx, cy, width, height)
    /// and the camera-to-world 4×4 `camera_to_world` (+X right, +Y down, +Z forward).
    fn camera<'py>(&self, py: Python<'py>, t: i64) -> PyResult<Bound<'py, PyAny>> {
        let t = self.check(t)?;
        let v = self.video.clone();
        let c = py.detach(|| v.camera(t)).map_err(data_error)?;
        camera_dict(py, &c)
    }

    /// Frame `t` as a dict: `rgb` (uint8 h×w×3), `depth` (float32 metres
    /// h×w), `panoptic` (uint32 ids h×w), `camera` (see `camera`) and `t`.
    fn frame<'py>(&self, py: Python<'py>, t: i64) -> PyResult<Bound<'py, PyDict>> {
        let t = self.check(t)?;
        let v = self.video.clone();
        let (rgb, depth, pan, cam) = py
            .detach(|| -> psg4d_data::Result<_> {
                Ok((v.rgb(t)?, v.depth(t)?, v.panoptic(t)?, v.camera(t)?))
            })
            .map_err(data_error)?;
        let (h, w) = self.shape();
        let d = PyDict::new(py);
        d.set_item("t", t)?;
        d.set_item("rgb", rgb_array(py, rgb)?)?;
        d.set_item(
            "depth",
            PyArray1::from_vec(py, depth.metres).reshape([h, w])?,
        )?;
        d.set_item("panoptic", PyArray1::from_vec(py, pan.ids).reshape([h, w])?)?;
        d.set_item("camera", camera_dict(py, &cam)?)?;
        Ok(d)
    }

    /// `video[t]` (negative from the end): `frame(t)`.
    fn __getitem__<'py>(&self, py: Python<'py>, t: i64) -> PyResult<Bound<'py, PyDict>> {
        let n = self.video.num_frames() as i64;
        self.frame(py, if t < 0 { t + n } else { t })
    }

    /// The ground-truth scene graph as a dict (the native JSON schema:
    /// entities with RLE mask tubes, relations with spans); read once.
    #[getter]
    fn scene_graph<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        if self.graph.get().is_none() {
            let (ds, id) = (self.ds.clone(), self.video.id().to_string());
            let g = py
                .detach(|| ds.scene_graph(&id, true))
                .map_err(data_error)?;
            let _ = self.graph.set(g);
        }
        to_py(py, self.graph.get().expect("set above"))
    }

    fn __repr__(&self) -> String {
        let (h, w) = self.video.size();
        format!(
            "psg4d.Video({:?}, frames={}, size={}x{})",
            self.video.id(),
            self.video.num_frames(),
            w,
            h
        )
    }
}

pub(crate) fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyDataset>()?;
    m.add_class::<PyVideo>()?;
    Ok(())
}
