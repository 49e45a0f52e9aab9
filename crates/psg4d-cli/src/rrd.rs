//! `--rerun out.rrd` of `psg4d viz` and `psg4d infer`: a Rerun recording of
//! the video and its scene graph (`psg4d_viz::rrd`). Needs the `rerun`
//! feature; without it, the flag is refused before any work is done.

use anyhow::Result;
use std::path::Path;

/// How to get a binary that can write recordings.
#[cfg(not(feature = "rerun"))]
const HOW: &str = "rebuild with `cargo build --release -p psg4d-cli --features rerun` \
     (or `cargo install --path crates/psg4d-cli --features rerun`)";

/// Errors early when `--rerun` is given to a binary without Rerun support.
pub fn check(rerun: Option<&Path>) -> Result<()> {
    #[cfg(not(feature = "rerun"))]
    if let Some(p) = rerun {
        anyhow::bail!(
            "--rerun {}: this psg4d was built without Rerun support; {HOW}",
            p.display()
        );
    }
    #[cfg(feature = "rerun")]
    if let Some(p) = rerun {
        if !p.extension().is_some_and(|e| e == "rrd") {
            anyhow::bail!(
                "--rerun {}: expected a file name ending in .rrd",
                p.display()
            );
        }
    }
    Ok(())
}

/// Writes the recording of `video` with `graph` to `out`, every `every`-th frame.
#[cfg(feature = "rerun")]
pub fn write(
    out: &Path,
    video: &dyn psg4d_data::Video,
    graph: &psg4d_core::SceneGraph4D,
    every: u32,
) -> Result<()> {
    use anyhow::Context;
    if let Some(dir) = out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("{}", dir.display()))?;
    }
    let opts = psg4d_viz::rrd::RecordingOptions {
        every,
        ..Default::default()
    };
    let s = psg4d_viz::rrd::write_recording(out, video, graph, &opts)?;
    println!(
        "wrote a Rerun recording of {} frames ({} points, {} centroid tracks, {} relations{}) to {}; open it with `rerun {}`",
        s.frames,
        s.points,
        s.tracks,
        s.relations,
        if s.masks_from_graph {
            ""
        } else {
            "; panoptic ids from the video"
        },
        out.display(),
        out.display()
    );
    Ok(())
}

/// Without the `rerun` feature [`check`] has already refused `--rerun`.
#[cfg(not(feature = "rerun"))]
pub fn write(
    out: &Path,
    _video: &dyn psg4d_data::Video,
    _graph: &psg4d_core::SceneGraph4D,
    _every: u32,
) -> Result<()> {
    check(Some(out))
}
