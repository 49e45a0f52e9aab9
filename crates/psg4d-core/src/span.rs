//! Inclusive frame ranges and temporal IoU of span sets.

use serde::{Deserialize, Serialize};

/// An inclusive frame range `[start, end]`, written in JSON as `[start, end]`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(from = "[u32; 2]", into = "[u32; 2]")]
pub struct Span {
    pub start: u32,
    pub end: u32,
}

impl From<[u32; 2]> for Span {
    fn from([start, end]: [u32; 2]) -> Self {
        Span { start, end }
    }
}

impl From<Span> for [u32; 2] {
    fn from(s: Span) -> Self {
        [s.start, s.end]
    }
}

impl Span {
    /// A span; `start` may exceed `end` only in unvalidated input.
    pub fn new(start: u32, end: u32) -> Self {
        Span { start, end }
    }

    /// Number of frames covered (0 for an inverted span).
    pub fn len(&self) -> u64 {
        if self.end < self.start {
            0
        } else {
            (self.end - self.start) as u64 + 1
        }
    }

    /// Whether the span covers no frame (only an inverted span does).
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Whether `frame` lies in the span.
    pub fn contains(&self, frame: u32) -> bool {
        self.start <= frame && frame <= self.end
    }
}

/// The frame set of a list of spans as sorted, disjoint half-open intervals
/// (overlapping and touching spans merged; inverted spans dropped).
pub fn normalize_spans(spans: &[Span]) -> Vec<(u64, u64)> {
    let mut iv: Vec<(u64, u64)> = spans
        .iter()
        .filter(|s| !s.is_empty())
        .map(|s| (s.start as u64, s.end as u64 + 1))
        .collect();
    iv.sort_unstable();
    let mut out: Vec<(u64, u64)> = Vec::with_capacity(iv.len());
    for (s, e) in iv {
        match out.last_mut() {
            Some(last) if s <= last.1 => last.1 = last.1.max(e),
            _ => out.push((s, e)),
        }
    }
    out
}

/// Number of distinct frames covered by `spans`.
pub fn span_frame_count(spans: &[Span]) -> u64 {
    normalize_spans(spans).iter().map(|(s, e)| e - s).sum()
}

/// `|F ∩ F'| / |F ∪ F'|` of the frame sets of two span lists (0 if both empty).
pub fn temporal_iou(a: &[Span], b: &[Span]) -> f64 {
    let na = normalize_spans(a);
    let nb = normalize_spans(b);
    let inter = crate::rle::intersect_intervals(na.iter().copied(), nb.iter().copied());
    let total: u64 = na.iter().chain(nb.iter()).map(|(s, e)| e - s).sum();
    let union = total - inter;
    if union == 0 {
        0.0
    } else {
        inter as f64 / union as f64
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn temporal_iou_of_multi_span_sets() {
        // {0..=9} vs {5..=14}: 5 shared of 15.
        assert_eq!(
            temporal_iou(&[Span::new(0, 9)], &[Span::new(5, 14)]),
            5.0 / 15.0
        );
        // Overlapping spans inside one set count each frame once.
        let a = [Span::new(0, 4), Span::new(3, 6), Span::new(10, 10)];
        assert_eq!(span_frame_count(&a), 8);
        let b = [Span::new(6, 10)];
        // a = {0..6, 10} (8 frames); b = {6..10} (5); a∩b = {6,10} (2); union 11.
        assert_eq!(temporal_iou(&a, &b), 2.0 / 11.0);
        assert_eq!(temporal_iou(&[], &[]), 0.0);
        assert_eq!(temporal_iou(&[Span::new(3, 3)], &[Span::new(3, 3)]), 1.0);
        // Touching spans merge.
        assert_eq!(
            normalize_spans(&[Span::new(5, 7), Span::new(0, 4)]),
            vec![(0, 8)]
        );
    }
}
