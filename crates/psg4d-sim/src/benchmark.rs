//! The frozen benchmark `psg4d-sim-v1`: fixed test sets that each shift
//! one thing away from the v1 world (the world the first models were
//! trained in), written by `psg4d simulate --benchmark` and scored by
//! `psg4d bench suite`. Every set's content is pinned by a SHA-256 digest
//! of its files ([`FROZEN`]); a change to the generator that alters a
//! benchmark video fails the test that regenerates it, and must come with
//! a new benchmark name rather than new digests under the old one.

use crate::{sensor, write::OutLayout, Preset, Scenes, SimConfig, SimReport};
use psg4d_data::{DataError, Progress, Result};
use sha2::{Digest, Sha256};
use std::path::{Path, PathBuf};

/// The benchmark's name, as `--benchmark` spells it.
pub const NAME: &str = "psg4d-sim-v1";

/// The manifest written beside the sets.
pub const MANIFEST: &str = "benchmark.json";

/// One test set of the benchmark.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BenchSet {
    /// Folder and row name.
    pub name: &'static str,
    /// What it shifts, in a few words (for tables and the manifest).
    pub what: &'static str,
    pub scenes: Scenes,
    /// One of the three realistic sensor models per video, else exact depth.
    pub realistic_sensor: bool,
}

/// The sets, in the order tables list them.
pub const SETS: [BenchSet; 5] = [
    BenchSet {
        name: "in-distribution",
        what: "v1 scenes, exact depth and colour",
        scenes: Scenes::V1,
        realistic_sensor: false,
    },
    BenchSet {
        name: "novel-compositions",
        what: "objects, episodes and acts drawn from the seed (v2), v1 appearance, exact sensor",
        scenes: Scenes::V2Compositions,
        realistic_sensor: false,
    },
    BenchSet {
        name: "novel-appearance",
        what: "v1 compositions, cameras, lights and proportions drawn (v2), exact sensor",
        scenes: Scenes::V2Appearance,
        realistic_sensor: false,
    },
    BenchSet {
        name: "realistic-sensor",
        what: "v1 scenes through a structured-light, stereo or time-of-flight model per video",
        scenes: Scenes::V1,
        realistic_sensor: true,
    },
    BenchSet {
        name: "novel-compositions-sensor",
        what: "novel compositions through the realistic sensors",
        scenes: Scenes::V2Compositions,
        realistic_sensor: true,
    },
];

/// The simulator options of one set: fixed sizes, frame counts and a seed
/// per preset and set that no shipped model's training data uses (training
/// seeds are below 1000; these start at 7001).
pub fn config(preset: Preset, set: &BenchSet) -> SimConfig {
    let k = SETS.iter().position(|s| s == set).unwrap_or(0) as u64;
    let (videos, frames, base) = match preset {
        Preset::Hoi => (10, 48, 7001),
        Preset::Gta => (8, 90, 7101),
    };
    SimConfig {
        preset,
        videos,
        frames,
        width: 320,
        height: 240,
        fps: 15.0,
        seed: base + k,
        splits: vec![("test".into(), 1.0)],
        scene: None,
        scene_every: None,
        sensor: None,
        sensors: if set.realistic_sensor {
            sensor::mixed().into_iter().map(Some).collect()
        } else {
            Vec::new()
        },
        scenes: set.scenes,
    }
}

/// The SHA-256 digests of the sets as frozen (lower-case hex, in the order
/// of [`SETS`]), over every file of the set folder in path order
/// ([`digest`]).
pub const FROZEN: [(Preset, [&str; 5]); 2] = [
    (
        Preset::Hoi,
        [
            "72faaf40bceaf079bdb02b73dd3941cedc83b4fbc2f8f79bde226c4219f2d307",
            "6b955f0dc79bcf0f964d4bf3258783ddd04d37147cf0e6003213e34e21c4c3e5",
            "b551057029eebb0127b47fa27ab45f945abbe1fd65f0d46e1819834a40bbf752",
            "269fecf5968a8212471f1d8e45cab0ba4b29bcae5ec5c719536201a2bb22d762",
            "a3a9619cb74caf2d0872ba5a2aed4bd02da21c3be6ce6e1b946815f8fc38ddcf",
        ],
    ),
    (
        Preset::Gta,
        [
            "b0af87f1dd1873510c82adb221d468301c9feb78f69e9acd7275e478d4990ccd",
            "8128d190d357f8a691f6df05e29a7a3f0d1b0e24f8b632af5f726d578dacfc7e",
            "d547e5b9972710a0aa471ce19d9ec4e0db2f1e9e08fc25866d94208ebc55cb53",
            "78b226902928f97c4e0b8a1d9495f2ecc43410f41ab29450004749dcca590780",
            "e24c060d70e9e2ab86141549eeb3af01ebbeb58e143fb7fdf97f6b539ea37854",
        ],
    ),
];

/// The frozen digest of one set.
pub fn frozen(preset: Preset, set: &BenchSet) -> &'static str {
    let k = SETS.iter().position(|s| s == set).unwrap_or(0);
    FROZEN
        .iter()
        .find(|(p, _)| *p == preset)
        .map(|(_, d)| d[k])
        .unwrap_or("")
}

/// SHA-256 over a folder's files: for each file in byte order of its
/// relative path (with `/`), the path, a NUL, the length as 8 little-endian
/// bytes and the contents. The simulator's run file is left out (it names
/// the options, which the manifest records, and its counts).
pub fn digest(dir: &Path) -> Result<String> {
    let mut files = Vec::new();
    collect(dir, dir, &mut files)?;
    files.sort();
    let mut h = Sha256::new();
    for rel in files {
        if rel == crate::write::RUN_FILE {
            continue;
        }
        let path = dir.join(&rel);
        let bytes = std::fs::read(&path).map_err(|e| DataError::io(&path, e))?;
        h.update(rel.as_bytes());
        h.update([0]);
        h.update((bytes.len() as u64).to_le_bytes());
        h.update(&bytes);
    }
    Ok(h.finalize().iter().map(|b| format!("{b:02x}")).collect())
}

fn collect(root: &Path, dir: &Path, out: &mut Vec<String>) -> Result<()> {
    let rd = std::fs::read_dir(dir).map_err(|e| DataError::io(dir, e))?;
    for entry in rd {
        let entry = entry.map_err(|e| DataError::io(dir, e))?;
        let path = entry.path();
        let kind = entry.file_type().map_err(|e| DataError::io(&path, e))?;
        if kind.is_dir() {
            collect(root, &path, out)?;
        } else {
            let rel = path.strip_prefix(root).unwrap_or(&path);
            let rel: Vec<String> = rel
                .components()
                .map(|c| c.as_os_str().to_string_lossy().into_owned())
                .collect();
            out.push(rel.join("/"));
        }
    }
    Ok(())
}

/// What writing the benchmark did, per set.
#[derive(Debug, Clone)]
pub struct Written {
    pub set: BenchSet,
    pub dir: PathBuf,
    pub report: SimReport,
    pub digest: String,
    /// Whether the digest is the frozen one.
    pub matches: bool,
}

/// Writes every set of `preset` under `out/<set>` (resumable, like any
/// simulation) and `out/benchmark.json`, the manifest: the benchmark's
/// name, each set's options, digest and whether it matches the frozen one.
/// A set whose digest differs from the frozen one is an error after the
/// manifest is written: it is not this benchmark.
pub fn write(preset: Preset, out: &Path, progress: &dyn Progress) -> Result<Vec<Written>> {
    let mut done = Vec::new();
    for set in SETS.iter() {
        let cfg = config(preset, set);
        let dir = out.join(set.name);
        let report = crate::simulate(&cfg, OutLayout::Native, &dir, progress)?;
        let digest = digest(&dir)?;
        let matches = digest == frozen(preset, set);
        done.push(Written {
            set: *set,
            dir,
            report,
            digest,
            matches,
        });
    }
    let manifest = serde_json::json!({
        "benchmark": NAME,
        "preset": preset,
        "sets": done.iter().map(|w| serde_json::json!({
            "name": w.set.name,
            "what": w.set.what,
            "options": config(preset, &w.set),
            "sha256": w.digest,
            "frozen": w.matches,
        })).collect::<Vec<_>>(),
    });
    let path = out.join(MANIFEST);
    let text =
        serde_json::to_string_pretty(&manifest).map_err(|e| DataError::Sim(e.to_string()))?;
    psg4d_core::io::write_atomic(&path, format!("{text}\n").as_bytes())
        .map_err(|e| DataError::io(&path, e))?;
    if let Some(w) = done.iter().find(|w| !w.matches) {
        return Err(DataError::Sim(format!(
            "{}: set {} has SHA-256 {} where {NAME} froze {}: this build's simulator no longer writes the frozen benchmark",
            w.dir.display(),
            w.set.name,
            w.digest,
            frozen(preset, &w.set)
        )));
    }
    Ok(done)
}
