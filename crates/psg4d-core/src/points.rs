//! Point masks: sorted, duplicate-free indices into one frame's point cloud.

/// The points of one entity in one frame of a point-cloud video.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct PointMask {
    indices: Vec<u32>,
}

impl PointMask {
    /// Builds a mask from indices in any order; duplicates collapse.
    pub fn from_unsorted(mut indices: Vec<u32>) -> Self {
        indices.sort_unstable();
        indices.dedup();
        Self { indices }
    }

    /// Builds a mask from indices that must already be strictly increasing;
    /// returns the position of the first offending index otherwise.
    pub fn from_sorted(indices: Vec<u32>) -> Result<Self, usize> {
        if let Some(i) = indices.windows(2).position(|w| w[0] >= w[1]) {
            return Err(i + 1);
        }
        Ok(Self { indices })
    }

    /// Keeps indices as given; for readers that validate afterwards.
    pub(crate) fn from_raw(indices: Vec<u32>) -> Self {
        Self { indices }
    }

    /// The sorted indices.
    pub fn indices(&self) -> &[u32] {
        &self.indices
    }

    /// Number of points.
    pub fn area(&self) -> u64 {
        self.indices.len() as u64
    }

    /// Number of points in both masks (a sorted merge walk).
    pub fn intersection_area(&self, other: &PointMask) -> u64 {
        let (a, b) = (&self.indices, &other.indices);
        let (mut i, mut j, mut n) = (0, 0, 0u64);
        while i < a.len() && j < b.len() {
            match a[i].cmp(&b[j]) {
                std::cmp::Ordering::Less => i += 1,
                std::cmp::Ordering::Greater => j += 1,
                std::cmp::Ordering::Equal => {
                    n += 1;
                    i += 1;
                    j += 1;
                }
            }
        }
        n
    }

    /// Points in either mask (a sorted merge).
    pub fn union(&self, other: &PointMask) -> PointMask {
        let (a, b) = (&self.indices, &other.indices);
        let mut out = Vec::with_capacity(a.len() + b.len());
        let (mut i, mut j) = (0, 0);
        while i < a.len() && j < b.len() {
            match a[i].cmp(&b[j]) {
                std::cmp::Ordering::Less => {
                    out.push(a[i]);
                    i += 1;
                }
                std::cmp::Ordering::Greater => {
                    out.push(b[j]);
                    j += 1;
                }
                std::cmp::Ordering::Equal => {
                    out.push(a[i]);
                    i += 1;
                    j += 1;
                }
            }
        }
        out.extend_from_slice(&a[i..]);
        out.extend_from_slice(&b[j..]);
        PointMask { indices: out }
    }

    /// Intersection over union (0 when both are empty).
    pub fn iou(&self, other: &PointMask) -> f64 {
        let inter = self.intersection_area(other);
        let union = self.area() + other.area() - inter;
        if union == 0 {
            0.0
        } else {
            inter as f64 / union as f64
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sorted_checks_and_iou() {
        assert_eq!(PointMask::from_sorted(vec![1, 3, 3]), Err(2));
        assert_eq!(PointMask::from_sorted(vec![4, 2]), Err(1));
        let a = PointMask::from_unsorted(vec![5, 1, 3, 3]);
        assert_eq!(a.indices(), &[1, 3, 5]);
        let b = PointMask::from_sorted(vec![3, 4, 5, 6]).unwrap();
        assert_eq!(a.intersection_area(&b), 2);
        assert_eq!(a.iou(&b), 2.0 / 5.0);
        assert_eq!(PointMask::default().iou(&PointMask::default()), 0.0);
    }

    #[test]
    fn union_merges_sorted_indices() {
        let a = PointMask::from_unsorted(vec![5, 1, 3]);
        let b = PointMask::from_unsorted(vec![3, 4, 9]);
        assert_eq!(a.union(&b).indices(), &[1, 3, 4, 5, 9]);
        assert_eq!(a.union(&PointMask::default()), a);
    }
}
