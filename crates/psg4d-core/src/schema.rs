//! Reading, writing and validating the native scene-graph JSON (`docs/formats.md` §2).

use crate::error::SchemaError;
use crate::graph::{Modality, SceneGraph4D};
use crate::io::write_atomic;
use crate::tube::Mask;
use std::collections::HashMap;
use std::fmt;
use std::path::Path;

/// One thing wrong with a scene graph, located by its JSON path.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Problem {
    /// JSON path such as `$.entities[3].tube.masks[0].size`.
    pub path: String,
    /// What was expected and what was found.
    pub message: String,
}

impl fmt::Display for Problem {
    fn fmt(&self, f: &mut fmt::Formatter) -> fmt::Result {
        write!(f, "{}: {}", self.path, self.message)
    }
}

/// Parses a scene graph without semantic validation. Syntax and type errors
/// name the JSON path of the offending field.
pub fn parse_scene_graph(bytes: &[u8], path: &Path) -> Result<SceneGraph4D, SchemaError> {
    let mut de = serde_json::Deserializer::from_slice(bytes);
    serde_path_to_error::deserialize(&mut de).map_err(|e| {
        let field = e.path().to_string();
        SchemaError::Parse {
            path: path.to_path_buf(),
            field: if field == "." {
                "$".to_string()
            } else {
                format!("$.{field}")
            },
            message: e.into_inner().to_string(),
        }
    })
}

/// Reads and validates a scene-graph file; every problem is listed in the error.
pub fn read_scene_graph(path: &Path) -> Result<SceneGraph4D, SchemaError> {
    let bytes = crate::io::read_limited(path, crate::io::max_json_bytes()).map_err(|source| {
        SchemaError::Io {
            path: path.to_path_buf(),
            source,
        }
    })?;
    let graph = parse_scene_graph(&bytes, path)?;
    let problems = validate(&graph);
    if !problems.is_empty() {
        return Err(invalid(path, &problems));
    }
    Ok(graph)
}

/// The error for a list of validation problems.
pub fn invalid(path: &Path, problems: &[Problem]) -> SchemaError {
    SchemaError::Invalid {
        path: path.to_path_buf(),
        count: problems.len(),
        list: problems
            .iter()
            .map(|p| format!("  {p}"))
            .collect::<Vec<_>>()
            .join("\n"),
    }
}

/// Serialises a scene graph as compact JSON with a trailing newline.
pub fn to_json_bytes(graph: &SceneGraph4D) -> Vec<u8> {
    let mut out = serde_json::to_vec(graph).expect("scene graphs always serialise");
    out.push(b'\n');
    out
}

/// Validates, then writes a scene graph atomically (temporary file + rename).
pub fn write_scene_graph(path: &Path, graph: &SceneGraph4D) -> Result<(), SchemaError> {
    let problems = validate(graph);
    if !problems.is_empty() {
        return Err(invalid(path, &problems));
    }
    write_atomic(path, &to_json_bytes(graph)).map_err(|source| SchemaError::Io {
        path: path.to_path_buf(),
        source,
    })
}

/// Every problem in a scene graph: duplicate ids, relations to missing
/// entities, spans and frames outside `[0, num_frames)`, names missing from the
/// vocabulary, masks of the wrong size or kind, unsorted frames or points,
/// non-finite scores and centroids.
pub fn validate(g: &SceneGraph4D) -> Vec<Problem> {
    let mut out = Vec::new();
    let mut push = |path: String, message: String| out.push(Problem { path, message });

    if g.video_id.is_empty() {
        push("$.video_id".into(), "expected a non-empty string".into());
    }
    if let Some(fps) = g.fps {
        if !(fps.is_finite() && fps > 0.0) {
            push(
                "$.fps".into(),
                format!("expected a positive number, found {fps}"),
            );
        }
    }
    for (list, name) in g.vocabulary.duplicates() {
        push(
            format!("$.vocabulary.{list}"),
            format!("{name:?} is listed more than once"),
        );
    }
    for (at, message) in g.vocabulary.predicate_group_problems() {
        push(format!("$.vocabulary.{at}"), message);
    }

    let mut first_index: HashMap<u32, usize> = HashMap::new();
    for (i, e) in g.entities.iter().enumerate() {
        let at = format!("$.entities[{i}]");
        if let Some(&j) = first_index.get(&e.id) {
            push(
                format!("{at}.id"),
                format!("duplicate id {} (first used at $.entities[{j}])", e.id),
            );
        } else {
            first_index.insert(e.id, i);
        }
        if g.vocabulary.category_index(&e.category).is_none() {
            push(
                format!("{at}.category"),
                format!(
                    "{:?} is not in the vocabulary's thing or stuff list",
                    e.category
                ),
            );
        }
        if let Some(s) = e.score {
            if !s.is_finite() {
                push(
                    format!("{at}.score"),
                    format!("expected a finite number, found {s}"),
                );
            }
        }
        let frames = e.tube.frames();
        for (k, &f) in frames.iter().enumerate() {
            if f >= g.num_frames {
                push(
                    format!("{at}.tube.frames[{k}]"),
                    format!("frame {f} outside [0, {})", g.num_frames),
                );
            }
            if k > 0 && frames[k - 1] >= f {
                push(
                    format!("{at}.tube.frames[{k}]"),
                    format!(
                        "frame {f} does not come after frame {}; expected strictly increasing frames",
                        frames[k - 1]
                    ),
                );
            }
        }
        for (k, m) in e.tube.masks().iter().enumerate() {
            let mp = format!("{at}.tube.masks[{k}]");
            match (m, g.modality) {
                (Mask::Pixels(r), Modality::Rgbd) => {
                    if r.size() != [g.height, g.width] {
                        push(
                            format!("{mp}.size"),
                            format!(
                                "expected [{}, {}] (the video's height and width), found [{}, {}]",
                                g.height,
                                g.width,
                                r.height(),
                                r.width()
                            ),
                        );
                    }
                }
                (Mask::Points(p), Modality::Points) => {
                    if let Some(w) = p.indices().windows(2).position(|w| w[0] >= w[1]) {
                        push(
                            format!("{mp}[{}]", w + 1),
                            "point indices must be strictly increasing".into(),
                        );
                    }
                }
                (Mask::Pixels(_), Modality::Points) => push(
                    mp,
                    "expected a list of point indices (modality \"points\"), found an RLE".into(),
                ),
                (Mask::Points(_), Modality::Rgbd) => push(
                    mp,
                    "expected an RLE object (modality \"rgbd\"), found a list of point indices"
                        .into(),
                ),
            }
        }
        if let Some(c) = &e.centroids {
            if c.len() != frames.len() {
                push(
                    format!("{at}.centroids"),
                    format!(
                        "expected one centroid per tube frame ({}), found {}",
                        frames.len(),
                        c.len()
                    ),
                );
            }
            for (k, p) in c.iter().enumerate() {
                if let Some(p) = p {
                    if p.iter().any(|v| !v.is_finite()) {
                        push(
                            format!("{at}.centroids[{k}]"),
                            "expected finite coordinates".into(),
                        );
                    }
                }
            }
        }
    }

    for (i, r) in g.relations.iter().enumerate() {
        let at = format!("$.relations[{i}]");
        for (field, id) in [("subject", r.subject), ("object", r.object)] {
            if !first_index.contains_key(&id) {
                push(format!("{at}.{field}"), format!("no entity has id {id}"));
            }
        }
        if g.vocabulary.predicate_index(&r.predicate).is_none() {
            push(
                format!("{at}.predicate"),
                format!("{:?} is not in the vocabulary's predicates", r.predicate),
            );
        }
        if let Some(s) = r.score {
            if !s.is_finite() {
                push(
                    format!("{at}.score"),
                    format!("expected a finite number, found {s}"),
                );
            }
        }
        if r.spans.is_empty() {
            push(format!("{at}.spans"), "expected at least one span".into());
        }
        if let Some(v) = r.extra.get(crate::graph::SPAN_SCORES) {
            if !r
                .span_scores()
                .is_some_and(|s| s.iter().all(|x| x.is_finite()))
            {
                push(
                    format!("{at}.{}", crate::graph::SPAN_SCORES),
                    format!(
                        "expected {} finite numbers, one per span, found {v}",
                        r.spans.len()
                    ),
                );
            }
        }
        for (k, s) in r.spans.iter().enumerate() {
            if s.start > s.end {
                push(
                    format!("{at}.spans[{k}]"),
                    format!("start {} after end {}", s.start, s.end),
                );
            } else if s.end >= g.num_frames {
                push(
                    format!("{at}.spans[{k}]"),
                    format!(
                        "span [{}, {}] outside [0, {})",
                        s.start, s.end, g.num_frames
                    ),
                );
            }
        }
    }
    out
}
