//! Reading real, imperfect annotations: what `--lenient` may skip, and the
//! report of everything it skipped.
//!
//! Strict reading (the default) stops at the first defect with an error
//! naming the file and the field. Lenient reading skips exactly three kinds
//! of defect — a frame with a missing file, a relation whose predicate is
//! not in the vocabulary, a span past the video's end — and records each
//! one here, so the user sees what was dropped. Nothing else is skipped.

use psg4d_core::{SceneGraph4D, Span, Vocabulary};
use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::sync::Mutex;

/// How a dataset is read.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ReadOptions {
    /// Skip (and report) missing frames, unknown predicates and spans past
    /// the video's end instead of stopping.
    pub lenient: bool,
}

/// The kinds of defect lenient reading skips.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum SkipKind {
    MissingFrame,
    UnknownPredicate,
    SpanPastEnd,
}

impl SkipKind {
    fn plural(self) -> &'static str {
        match self {
            SkipKind::MissingFrame => "missing frames",
            SkipKind::UnknownPredicate => "relations with a predicate outside the vocabulary",
            SkipKind::SpanPastEnd => "spans past the video's end",
        }
    }
}

/// One skipped defect: where it is and what was dropped.
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct Skip {
    pub kind: SkipKind,
    /// The file that has the defect (or lacks the frame).
    pub file: PathBuf,
    /// The field in it (`data[0].relations[3]`) or the frame (`frame 17`).
    pub field: String,
    /// What was found and what was done.
    pub detail: String,
}

impl std::fmt::Display for Skip {
    fn fmt(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        write!(
            f,
            "{}: {}: {}",
            self.file.display(),
            self.field,
            self.detail
        )
    }
}

/// The skips of one dataset, each recorded once however often a video is read.
#[derive(Debug, Default)]
pub struct Skips(Mutex<BTreeSet<Skip>>);

impl Skips {
    pub fn push(&self, skip: Skip) {
        self.0.lock().unwrap().insert(skip);
    }

    /// All skips, by kind, file and field.
    pub fn list(&self) -> Vec<Skip> {
        self.0.lock().unwrap().iter().cloned().collect()
    }
}

/// How many examples of each kind the summary shows.
pub const EXAMPLES: usize = 3;

/// The report printed after a lenient run: one line per kind with its
/// count, then its first examples. Empty when nothing was skipped.
pub fn summary(skips: &[Skip]) -> Vec<String> {
    let mut out = Vec::new();
    if skips.is_empty() {
        return out;
    }
    out.push(format!(
        "--lenient skipped {} defect(s); strict reading would have stopped at the first",
        skips.len()
    ));
    for kind in [
        SkipKind::MissingFrame,
        SkipKind::UnknownPredicate,
        SkipKind::SpanPastEnd,
    ] {
        let of: Vec<&Skip> = skips.iter().filter(|s| s.kind == kind).collect();
        if of.is_empty() {
            continue;
        }
        out.push(format!("  {} {}", of.len(), kind.plural()));
        for s in of.iter().take(EXAMPLES) {
            out.push(format!("    {s}"));
        }
        if of.len() > EXAMPLES {
            out.push(format!("    … and {} more", of.len() - EXAMPLES));
        }
    }
    out
}

/// Applies lenient reading to an annotation-built graph before it is
/// validated: drops relations whose predicate is outside `vocab` and spans
/// that end at or past `num_frames`, recording each. `field` names relation
/// `k` in the annotation file at `path`. Relations left without spans are
/// dropped too (said in the skip's detail).
pub fn drop_bad_relations(
    g: &mut SceneGraph4D,
    vocab: &Vocabulary,
    path: &Path,
    field: impl Fn(usize) -> String,
    skips: &Skips,
) {
    let n = g.num_frames;
    let mut keep = Vec::with_capacity(g.relations.len());
    for (k, mut r) in std::mem::take(&mut g.relations).into_iter().enumerate() {
        if vocab.predicate_index(&r.predicate).is_none() {
            skips.push(Skip {
                kind: SkipKind::UnknownPredicate,
                file: path.to_path_buf(),
                field: field(k),
                detail: format!(
                    "predicate {:?} is not in the vocabulary; relation skipped",
                    r.predicate
                ),
            });
            continue;
        }
        let (inside, past): (Vec<Span>, Vec<Span>) = r.spans.iter().partition(|s| s.end < n);
        for s in &past {
            let rest = if inside.is_empty() {
                "; the relation has no other span and is skipped"
            } else {
                ""
            };
            skips.push(Skip {
                kind: SkipKind::SpanPastEnd,
                file: path.to_path_buf(),
                field: field(k),
                detail: format!(
                    "span [{}, {}] ends past the video's last frame {}; span skipped{rest}",
                    s.start,
                    s.end,
                    n.saturating_sub(1)
                ),
            });
        }
        if inside.is_empty() {
            continue;
        }
        r.spans = inside;
        keep.push(r);
    }
    g.relations = keep;
}

/// Renumbers relation spans after frames were skipped: `kept` lists the
/// original index of every frame kept, in order. A span keeps the kept
/// frames inside it, which are consecutive in the new numbering; a span
/// with none is dropped, and a relation with no span left is dropped.
/// Returns how many relations were dropped.
pub fn renumber_spans(g: &mut SceneGraph4D, kept: &[u32]) -> usize {
    let before = g.relations.len();
    for r in &mut g.relations {
        r.spans = r
            .spans
            .iter()
            .filter_map(|s| {
                let first = kept.partition_point(|&f| f < s.start);
                let end = kept.partition_point(|&f| f <= s.end);
                (first < end).then(|| Span::new(first as u32, (end - 1) as u32))
            })
            .collect();
    }
    g.relations.retain(|r| !r.spans.is_empty());
    before - g.relations.len()
}

#[cfg(test)]
mod tests {
    use super::*;
    use psg4d_core::{Modality, Relation};

    #[test]
    fn spans_follow_the_kept_frames() {
        let vocab = Vocabulary::from_strs(&["a"], &[], &["on"]);
        let mut g = SceneGraph4D::new("v", 8, 1, 1, Modality::Rgbd, vocab);
        g.relations = vec![
            Relation::new(1, 2, "on", vec![Span::new(0, 3), Span::new(5, 7)]),
            Relation::new(1, 2, "on", vec![Span::new(2, 2)]),
        ];
        // Frames 2 and 6 missing: 0 1 3 4 5 7 become 0..6.
        let dropped = renumber_spans(&mut g, &[0, 1, 3, 4, 5, 7]);
        assert_eq!(dropped, 1);
        assert_eq!(g.relations.len(), 1);
        assert_eq!(g.relations[0].spans, vec![Span::new(0, 2), Span::new(4, 5)]);
    }
}
