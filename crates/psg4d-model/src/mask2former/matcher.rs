//! Hungarian matching of queries to ground-truth segments (Mask2Former):
//! cost = `w_class · (−p(class))` + `w_bce · BCE` + `w_dice · dice` on a
//! shared set of sampled points; one-to-one, each target matched once.

use psg4d_core::assign::hungarian;

/// Cost weights (Mask2Former's defaults: 2, 5, 5).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CostWeights {
    pub class: f32,
    pub bce: f32,
    pub dice: f32,
}

impl Default for CostWeights {
    fn default() -> Self {
        CostWeights {
            class: 2.0,
            bce: 5.0,
            dice: 5.0,
        }
    }
}

fn softplus(x: f32) -> f32 {
    if x > 20.0 {
        x
    } else {
        (1.0 + x.exp()).ln()
    }
}

/// `probs`: Q×(K+1) class probabilities; `logits`: Q×P mask logits at the
/// points; `targets`: M×P in {0, 1}; `labels`: M classes. Returns, for each
/// target, its query.
pub fn match_queries(
    probs: &[Vec<f32>],
    logits: &[Vec<f32>],
    targets: &[Vec<f32>],
    labels: &[usize],
    w: CostWeights,
) -> Vec<usize> {
    let (q, m) = (probs.len(), targets.len());
    if m == 0 || q == 0 {
        return Vec::new();
    }
    let n = q.max(m);
    let mut cost = vec![vec![0i64; n]; n];
    for i in 0..q {
        let p = logits[i].len() as f32;
        let sig: Vec<f32> = logits[i]
            .iter()
            .map(|&x| 1.0 / (1.0 + (-x).exp()))
            .collect();
        let sig_sum: f32 = sig.iter().sum();
        for j in 0..m {
            let t = &targets[j];
            let mut bce = 0.0;
            let mut inter = 0.0;
            let mut tsum = 0.0;
            for k in 0..t.len() {
                let x = logits[i][k];
                bce += if t[k] > 0.5 {
                    softplus(-x)
                } else {
                    softplus(x)
                };
                inter += sig[k] * t[k];
                tsum += t[k];
            }
            let dice = 1.0 - (2.0 * inter + 1.0) / (sig_sum + tsum + 1.0);
            let c = w.class * -probs[i][labels[j]] + w.bce * bce / p + w.dice * dice;
            cost[i][j] = (c as f64 * 1e6).round() as i64;
        }
    }
    // Rows are queries; `assign[i]` is the column of row i.
    let assign = hungarian(&cost);
    let mut out = vec![usize::MAX; m];
    for (i, &j) in assign.iter().enumerate() {
        if i < q && j < m {
            out[j] = i;
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_query_that_fits_each_target_wins() {
        // Two targets on 4 points; query 2 fits target 0, query 0 fits target 1.
        let targets = vec![vec![1.0, 1.0, 0.0, 0.0], vec![0.0, 0.0, 1.0, 1.0]];
        let logits = vec![
            vec![-5.0, -5.0, 5.0, 5.0],
            vec![0.0; 4],
            vec![5.0, 5.0, -5.0, -5.0],
        ];
        let probs = vec![
            vec![0.1, 0.8, 0.1],
            vec![0.4, 0.4, 0.2],
            vec![0.8, 0.1, 0.1],
        ];
        assert_eq!(
            match_queries(&probs, &logits, &targets, &[0, 1], CostWeights::default()),
            vec![2, 0]
        );
        // With masks uninformative, the class decides.
        let flat = vec![vec![0.0; 4]; 3];
        assert_eq!(
            match_queries(&probs, &flat, &targets, &[0, 1], CostWeights::default()),
            vec![2, 0]
        );
        assert!(match_queries(&probs, &logits, &[], &[], CostWeights::default()).is_empty());
    }
}
