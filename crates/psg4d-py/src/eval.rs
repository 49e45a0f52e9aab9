//! `psg4d.eval`: the engine of `psg4d eval` (`psg4d_eval::run` over
//! `psg4d_data::graphs::GraphSource`s, then `Report::to_json`), so the
//! numbers are the CLI's to the last bit.

use crate::{data_error, value_error};
use psg4d_core::{parse_scene_graph, SceneGraph4D};
use psg4d_data::graphs::GraphSource;
use psg4d_eval::{GraphStore, Protocol, RunOptions};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList, PyString, PyTuple};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// A dataset, folder, file or graphs from Python, for the engine (the
/// CLI's `Store`).
struct Store(GraphSource);

impl GraphStore for Store {
    fn ids(&self) -> Vec<String> {
        self.0.ids()
    }
    fn contains(&self, id: &str) -> bool {
        self.0.contains(id)
    }
    fn load(&self, id: &str) -> Result<SceneGraph4D, String> {
        self.0.load(id).map_err(|e| e.to_string())
    }
}

/// What the caller passed: a path, or scene graphs as Python objects.
enum Input {
    Path(PathBuf),
    Graphs(BTreeMap<String, SceneGraph4D>, &'static str),
}

/// `json.dumps(obj)` parsed as a scene graph; errors name `label`.
fn graph_from_py(obj: &Bound<'_, PyAny>, label: &str) -> PyResult<SceneGraph4D> {
    let json = obj.py().import("json")?;
    let text: String = json
        .call_method1("dumps", (obj,))
        .map_err(|e| value_error(format!("{label}: cannot be written as JSON ({e})")))?
        .extract()?;
    parse_scene_graph(text.as_bytes(), Path::new(label)).map_err(|e| value_error(e.to_string()))
}

fn insert(map: &mut BTreeMap<String, SceneGraph4D>, g: SceneGraph4D, label: &str) -> PyResult<()> {
    if map.contains_key(&g.video_id) {
        return Err(value_error(format!(
            "{label}: duplicate video id {:?}",
            g.video_id
        )));
    }
    map.insert(g.video_id.clone(), g);
    Ok(())
}

/// A scene-graph dict has the schema's top-level keys; anything else is a
/// mapping of video id to scene-graph dict.
fn looks_like_graph(d: &Bound<'_, PyDict>) -> PyResult<bool> {
    Ok(d.contains("format")? || (d.contains("video_id")? && d.contains("entities")?))
}

fn input(obj: &Bound<'_, PyAny>, side: &str) -> PyResult<Input> {
    if let Ok(d) = obj.cast::<PyDict>() {
        let mut map = BTreeMap::new();
        if looks_like_graph(d)? {
            insert(&mut map, graph_from_py(obj, side)?, side)?;
        } else {
            for (k, v) in d.iter() {
                let key: String = k.extract().map_err(|_| {
                    value_error(format!(
                        "{side}: expected a scene-graph dict or a dict of video id -> scene-graph dict; found a key that is not a string"
                    ))
                })?;
                let label = format!("{side}[{key:?}]");
                let g = graph_from_py(&v, &label)?;
                if g.video_id != key {
                    return Err(value_error(format!(
                        "{label}: video_id: expected {key:?} (from the key), found {:?}",
                        g.video_id
                    )));
                }
                insert(&mut map, g, &label)?;
            }
            if map.is_empty() {
                return Err(value_error(format!(
                    "{side}: no scene graphs (an empty dict)"
                )));
            }
        }
        return Ok(Input::Graphs(map, "<dict>"));
    }
    if obj.is_instance_of::<PyList>() || obj.is_instance_of::<PyTuple>() {
        let mut map = BTreeMap::new();
        for (i, v) in obj.try_iter()?.enumerate() {
            let label = format!("{side}[{i}]");
            insert(&mut map, graph_from_py(&v?, &label)?, &label)?;
        }
        if map.is_empty() {
            return Err(value_error(format!(
                "{side}: no scene graphs (an empty list)"
            )));
        }
        return Ok(Input::Graphs(map, "<list>"));
    }
    if obj.is_instance_of::<PyString>() || obj.hasattr("__fspath__")? {
        let path: PathBuf = obj.extract()?;
        return Ok(Input::Path(path));
    }
    Err(pyo3::exceptions::PyTypeError::new_err(format!(
        "{side}: expected a path (str or os.PathLike), a scene-graph dict, a dict of video id -> scene-graph dict, or a list of scene-graph dicts"
    )))
}

fn protocol(name: &str) -> PyResult<Protocol> {
    Ok(match name {
        "psg4d" => Protocol::Psg4d,
        "pvsg" => Protocol::Pvsg,
        "vidvrd" => Protocol::Vidvrd,
        _ => {
            return Err(value_error(format!(
                "protocol: expected \"psg4d\", \"pvsg\" or \"vidvrd\", got {name:?}"
            )))
        }
    })
}

/// `eval(gt, pred, protocol="psg4d", k=None, lenient=False)`: R@K / mR@K
/// (and stage-1 metrics) as `psg4d eval --json` writes them, as Python
/// dicts and lists. `gt` and `pred` are each a dataset (any layout), a
/// folder of scene graphs, a `.json` / `.jsonl` file, a scene-graph dict,
/// a dict of video id -> scene-graph dict, or a list of scene-graph dicts.
/// `k` defaults to the protocol's (20, 50, 100; 10, 20, 50 for vidvrd).
/// `lenient` reads a ground-truth dataset as `--lenient` does; what it
/// skipped is reported as Python warnings.
#[pyfunction]
#[pyo3(signature = (gt, pred, protocol = "psg4d", k = None, lenient = false))]
fn eval<'py>(
    py: Python<'py>,
    gt: &Bound<'py, PyAny>,
    pred: &Bound<'py, PyAny>,
    protocol: &str,
    k: Option<&Bound<'py, PyAny>>,
    lenient: bool,
) -> PyResult<Bound<'py, PyAny>> {
    let protocol = self::protocol(protocol)?;
    let k: Vec<usize> = match k {
        None => protocol.default_k(),
        Some(v) if v.extract::<i64>().is_ok() => vec![positive_k(v.extract::<i64>()?)?],
        Some(v) if v.is_instance_of::<PyString>() => {
            // "20,50,100", as on the command line.
            let s: String = v.extract()?;
            let mut out = Vec::new();
            for part in s.split(',') {
                let k: i64 = part.trim().parse().map_err(|_| {
                    value_error(format!(
                        "--k: expected positive K values, e.g. 20,50,100, got {s:?}"
                    ))
                })?;
                out.push(positive_k(k)?);
            }
            out
        }
        Some(v) => {
            let mut out = Vec::new();
            for x in v.try_iter()? {
                out.push(positive_k(x?.extract::<i64>()?)?);
            }
            out
        }
    };
    let gt_in = input(gt, "gt")?;
    let pred_in = input(pred, "pred")?;
    let options = psg4d_data::ReadOptions { lenient };
    let (partial, skipped) = py
        .detach(|| -> Result<_, Failure> {
            let (gt_store, gt_label) = open(gt_in, options)?;
            let (pred_store, pred_label) = open(pred_in, psg4d_data::ReadOptions::default())?;
            let opts = RunOptions {
                protocol,
                k,
                shard: None,
            };
            let mut partial =
                psg4d_eval::run(&gt_store, &pred_store, &opts, &|| {}).map_err(Failure::Run)?;
            let skipped = match &gt_store.0 {
                GraphSource::Dataset(d) => psg4d_data::lenient::summary(&d.skipped()),
                _ => Vec::new(),
            };
            partial
                .inputs
                .insert("ground_truth".into(), gt_label.into());
            partial
                .inputs
                .insert("predictions".into(), pred_label.into());
            Ok((partial, skipped))
        })
        .map_err(Failure::into_py)?;
    if !skipped.is_empty() {
        let warnings = py.import("warnings")?;
        for line in &skipped {
            warnings.call_method1("warn", (line.as_str(),))?;
        }
    }
    let text = serde_json::to_string(&partial.report().to_json())
        .map_err(|e| value_error(format!("report: {e}")))?;
    py.import("json")?.call_method1("loads", (text,))
}

fn positive_k(k: i64) -> PyResult<usize> {
    if k <= 0 {
        return Err(value_error(
            "--k: expected positive K values, e.g. 20,50,100",
        ));
    }
    Ok(k as usize)
}

/// Errors from the detached part, turned into Python exceptions afterwards.
enum Failure {
    Data(psg4d_data::DataError),
    Run(psg4d_eval::RunError),
}

impl Failure {
    fn into_py(self) -> PyErr {
        match self {
            Failure::Data(e) => data_error(e),
            Failure::Run(e) => value_error(e.to_string()),
        }
    }
}

/// The store and the `inputs` label (the path as given, as the CLI writes it).
fn open(i: Input, options: psg4d_data::ReadOptions) -> Result<(Store, String), Failure> {
    match i {
        Input::Path(p) => {
            let source = GraphSource::open_with(&p, options).map_err(Failure::Data)?;
            Ok((Store(source), p.display().to_string()))
        }
        Input::Graphs(map, label) => Ok((Store(GraphSource::Parsed(map)), label.to_string())),
    }
}

pub(crate) fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(eval, m)?)?;
    Ok(())
}
