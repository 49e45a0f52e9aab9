//! Mask2Former's losses on one prediction: cross-entropy over all queries
//! (matched ones get their target's class, the rest "no object", weighted
//! 0.1), and sigmoid BCE + dice on sampled points of matched masks.

use super::matcher::{match_queries, CostWeights};
use candle_core::{DType, Device, IndexOp, Result, Tensor, D};

/// One image's ground truth: at mask resolution, or at any resolution
/// with [`LossWeights::point_sampling`].
#[derive(Debug, Clone)]
pub struct Target {
    /// Class index per segment.
    pub labels: Vec<usize>,
    /// `M×h×w` binary masks (f32).
    pub masks: Tensor,
}

/// Loss weights (Mask2Former's: 2, 5, 5; no-object 0.1).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LossWeights {
    pub class: f64,
    pub bce: f64,
    pub dice: f64,
    pub no_object: f32,
    pub points: usize,
    /// `None`: targets at mask resolution, supervised at `points` sampled
    /// cells. `Some((oversample, importance))`: targets at any resolution,
    /// supervised as Mask2Former does at continuous points — uniform ones
    /// for the matcher, importance-sampled ones for the mask losses.
    pub point_sampling: Option<(f32, f32)>,
}

impl Default for LossWeights {
    fn default() -> Self {
        LossWeights {
            class: 2.0,
            bce: 5.0,
            dice: 5.0,
            no_object: 0.1,
            points: 256,
            point_sampling: None,
        }
    }
}

/// `class`: `Q×(K+1)` logits; `masks`: `Q×h×w` logits. `points`: sampled
/// flat indices shared by the matcher and the mask losses.
pub fn image_loss(
    class: &Tensor,
    masks: &Tensor,
    target: &Target,
    points: &Tensor,
    w: &LossWeights,
) -> Result<Tensor> {
    let q = class.dim(0)?;
    let m = target.labels.len();
    let (_, h, wd) = masks.dims3()?;
    let pl = masks.reshape((q, h * wd))?.index_select(points, 1)?; // Q×P
    let tp = if m > 0 {
        Some(target.masks.reshape((m, h * wd))?.index_select(points, 1)?) // M×P
    } else {
        None
    };
    matched_loss(class, &pl, tp.as_ref(), target, w, &mut |pairs| {
        let dev = class.device();
        let n = pairs.len();
        let qi: Vec<u32> = pairs.iter().map(|p| p.1 as u32).collect();
        let ti: Vec<u32> = pairs.iter().map(|p| p.0 as u32).collect();
        let sel = pl.index_select(&Tensor::from_vec(qi, n, dev)?, 0)?; // n×P
        let tp = tp
            .as_ref()
            .expect("targets when pairs")
            .index_select(&Tensor::from_vec(ti, n, dev)?, 0)?;
        Ok((sel, tp))
    })
}

/// As [`image_loss`], with targets at any resolution (`M×H×W`) and
/// Mask2Former's point supervision: the matcher compares predictions and
/// targets at `uniform` points; each matched pair's BCE and dice are taken
/// at points importance-sampled from its predicted mask
/// ([`super::point_sample::importance_points`]).
pub fn image_loss_points(
    class: &Tensor,
    masks: &Tensor,
    target: &Target,
    uniform: &[super::point_sample::Point],
    (oversample, importance): (f32, f32),
    w: &LossWeights,
    rng: &mut psg4d_core::Rng,
) -> Result<Tensor> {
    use super::point_sample::{importance_points, point_sample};
    let pl = point_sample(masks, uniform)?; // Q×P
    let tp = if target.labels.is_empty() {
        None
    } else {
        Some(point_sample(&target.masks, uniform)?) // M×P
    };
    matched_loss(class, &pl, tp.as_ref(), target, w, &mut |pairs| {
        let (mut sel, mut tgt) = (Vec::new(), Vec::new());
        for &(j, qi) in pairs {
            let pred = masks.narrow(0, qi, 1)?;
            let pts = importance_points(&pred, uniform.len(), oversample, importance, rng)?;
            sel.push(point_sample(&pred, &pts[0])?);
            tgt.push(point_sample(&target.masks.narrow(0, j, 1)?, &pts[0])?);
        }
        Ok((Tensor::cat(&sel, 0)?, Tensor::cat(&tgt, 0)?))
    })
}

/// Gives the `n×P` (prediction, target) mask values of matched
/// `(target, query)` pairs.
type PairsAt<'a> = dyn FnMut(&[(usize, usize)]) -> Result<(Tensor, Tensor)> + 'a;

/// The loss given predicted mask logits `pl` (`Q×P`) and target masks `tp`
/// (`M×P`) at the matcher's points: Hungarian matching, cross-entropy over
/// every query, and BCE + dice on the `n×P` (prediction, target) pairs
/// that `pairs_at` gives for the matched `(target, query)` pairs.
fn matched_loss(
    class: &Tensor,
    pl: &Tensor,
    tp: Option<&Tensor>,
    target: &Target,
    w: &LossWeights,
    pairs_at: &mut PairsAt,
) -> Result<Tensor> {
    let (q, k1) = class.dims2()?;
    let no_obj = k1 - 1;
    let dev = class.device();
    let assign = match tp {
        Some(tp) => {
            let probs: Vec<Vec<f32>> =
                candle_nn::ops::softmax(&class.detach(), D::Minus1)?.to_vec2()?;
            match_queries(
                &probs,
                &pl.detach().to_vec2()?,
                &tp.to_vec2()?,
                &target.labels,
                CostWeights::default(),
            )
        }
        None => Vec::new(),
    };
    // Classification over every query.
    // With more targets than queries some stay unmatched (`usize::MAX`).
    let pairs: Vec<(usize, usize)> = assign
        .iter()
        .enumerate()
        .filter(|(_, &qi)| qi != usize::MAX)
        .map(|(j, &qi)| (j, qi))
        .collect();
    let mut labels = vec![no_obj as u32; q];
    for &(j, qi) in &pairs {
        labels[qi] = target.labels[j] as u32;
    }
    let weights: Vec<f32> = labels
        .iter()
        .map(|&l| {
            if l as usize == no_obj {
                w.no_object
            } else {
                1.0
            }
        })
        .collect();
    let lt = Tensor::from_vec(labels, q, dev)?;
    let wt = Tensor::from_vec(weights, q, dev)?;
    let logp = candle_nn::ops::log_softmax(class, D::Minus1)?;
    let nll = logp.gather(&lt.unsqueeze(1)?, 1)?.squeeze(1)?.neg()?;
    let ce = ((nll * &wt)?.sum_all()? / wt.sum_all()?)?;
    let mut loss = (ce * w.class)?;
    if tp.is_some() && !pairs.is_empty() {
        let (sel, tp) = pairs_at(&pairs)?;
        // BCE with logits: softplus(x) − t·x, stable form max(x,0) − t·x + log(1 + e^{−|x|}).
        let relu = sel.relu()?;
        let bce =
            ((relu - (&sel * &tp)?)? + (sel.abs()?.neg()?.exp()? + 1.0)?.log()?)?.mean_all()?;
        let sig = candle_nn::ops::sigmoid(&sel)?;
        let inter = (&sig * &tp)?.sum(1)?;
        let dice = (1.0 - ((inter * 2.0)? + 1.0)?.div(&((sig.sum(1)? + tp.sum(1)?)? + 1.0)?)?)?
            .mean_all()?;
        loss = ((loss + (bce * w.bce)?)? + (dice * w.dice)?)?;
    }
    Ok(loss)
}

/// Random flat point indices in `[0, n)`, deterministic per seed.
pub fn sample_points(n: usize, count: usize, seed: u64, dev: &Device) -> Result<Tensor> {
    let mut s = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
    let idx: Vec<u32> = (0..count)
        .map(|_| {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            (s % n as u64) as u32
        })
        .collect();
    Tensor::from_vec(idx, count, dev)
}

/// Sums the loss over a batch and every decoder layer (deep supervision),
/// averaged over images.
pub fn batch_loss(
    preds: &[(Tensor, Tensor)],
    targets: &[Target],
    w: &LossWeights,
    seed: u64,
) -> Result<Tensor> {
    batch_loss_from(preds, targets, w, seed, 0)
}

/// [`batch_loss`] of images `first..first + targets.len()` of a larger
/// batch (a part of it run on its own thread): each image draws the
/// points it would draw in the whole batch. The mean is over this part.
pub fn batch_loss_from(
    preds: &[(Tensor, Tensor)],
    targets: &[Target],
    w: &LossWeights,
    seed: u64,
    first: usize,
) -> Result<Tensor> {
    let (_, _, h, wd) = preds[0].1.dims4()?;
    let dev = preds[0].0.device().clone();
    let mut total = Tensor::zeros((), DType::F32, &dev)?;
    for (b, t) in targets.iter().enumerate() {
        let image = first + b;
        if let Some(sampling) = w.point_sampling {
            let mut rng = psg4d_core::Rng::derive(seed, image as u64);
            let uniform = super::point_sample::uniform_points(w.points, &mut rng);
            for (class, masks) in preds {
                let l = image_loss_points(
                    &class.i(b)?,
                    &masks.i(b)?,
                    t,
                    &uniform,
                    sampling,
                    w,
                    &mut rng,
                )?;
                total = (total + l)?;
            }
            continue;
        }
        let points = sample_points(h * wd, w.points, seed.wrapping_add(image as u64), &dev)?;
        for (class, masks) in preds {
            total = (total + image_loss(&class.i(b)?, &masks.i(b)?, t, &points, w)?)?;
        }
    }
    total / targets.len().max(1) as f64
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn point_supervision_sees_an_object_smaller_than_a_mask_cell() {
        // A 3×3-pixel object in a 64×64 input; the masks are 16×16 (1/4),
        // where it covers less than one cell: cell targets would drop it.
        let dev = Device::Cpu;
        let mut gt = vec![0f32; 64 * 64];
        for y in 30..33 {
            for x in 20..23 {
                gt[y * 64 + x] = 1.0;
            }
        }
        let target = Target {
            labels: vec![1],
            masks: Tensor::from_vec(gt, (1, 64, 64), &dev).unwrap(),
        };
        let class = candle_core::Var::from_tensor(
            &Tensor::new(&[[0f32, 1.0, 0.0], [0.0, 0.0, 1.0]], &dev).unwrap(),
        )
        .unwrap();
        let masks = candle_core::Var::zeros((2, 16, 16), DType::F32, &dev).unwrap();
        let w = LossWeights {
            point_sampling: Some((3.0, 0.75)),
            ..LossWeights::default()
        };
        let mut rng = psg4d_core::Rng::new(3);
        let uniform = crate::mask2former::point_sample::uniform_points(w.points, &mut rng);
        let loss = image_loss_points(
            class.as_tensor(),
            masks.as_tensor(),
            &target,
            &uniform,
            (3.0, 0.75),
            &w,
            &mut rng,
        )
        .unwrap();
        let lv = loss.to_scalar::<f32>().unwrap();
        // Classification alone would be 2 · CE; the mask terms add to it.
        let class_only = image_loss_points(
            class.as_tensor(),
            masks.as_tensor(),
            &Target {
                labels: vec![],
                masks: Tensor::zeros((0, 64, 64), DType::F32, &dev).unwrap(),
            },
            &uniform,
            (3.0, 0.75),
            &w,
            &mut psg4d_core::Rng::new(3),
        )
        .unwrap()
        .to_scalar::<f32>()
        .unwrap();
        assert!(
            lv.is_finite() && lv > class_only + 1.0,
            "{lv} vs {class_only}"
        );
        let g = loss.backward().unwrap();
        let gm: Vec<f32> = g
            .get(&masks)
            .unwrap()
            .flatten_all()
            .unwrap()
            .to_vec1()
            .unwrap();
        assert!(
            gm.iter().any(|&x| x != 0.0),
            "the mask logits get a gradient"
        );
    }

    #[test]
    fn loss_by_hand() {
        let dev = Device::Cpu;
        let class = Tensor::new(&[[2f32, 0.0, 0.0], [0.0, 0.0, 2.0]], &dev).unwrap();
        let masks = Tensor::new(&[[[2f32, -2.0]], [[0.0, 0.0]]], &dev).unwrap();
        let target = Target {
            labels: vec![0],
            masks: Tensor::new(&[[[1f32, 0.0]]], &dev).unwrap(),
        };
        let points = Tensor::new(&[0u32, 1], &dev).unwrap();
        let got = image_loss(&class, &masks, &target, &points, &LossWeights::default())
            .unwrap()
            .to_scalar::<f32>()
            .unwrap() as f64;
        let e2 = 2f64.exp();
        // Both queries have −log(e²/(e²+2)): query 0 for class 0, query 1 for no-object.
        let l = -(e2 / (e2 + 2.0)).ln();
        let ce = (l * 1.0 + l * 0.1) / 1.1;
        let bce = (1.0 + (-2f64).exp()).ln();
        let s = 1.0 / (1.0 + (-2f64).exp());
        let dice = 1.0 - (2.0 * s + 1.0) / (s + (1.0 - s) + 1.0 + 1.0);
        let want = 2.0 * ce + 5.0 * bce + 5.0 * dice;
        assert!((got - want).abs() < 1e-5, "{got} vs {want}");
        // No targets: only the no-object cross-entropy remains.
        let empty = Target {
            labels: vec![],
            masks: Tensor::zeros((0, 1, 2), DType::F32, &dev).unwrap(),
        };
        let got = image_loss(&class, &masks, &empty, &points, &LossWeights::default())
            .unwrap()
            .to_scalar::<f32>()
            .unwrap() as f64;
        let l0 = -(1.0 / (e2 + 2.0)).ln();
        assert!(
            (got - 2.0 * (l0 * 0.1 + l * 0.1) / 0.2).abs() < 1e-5,
            "{got}"
        );
    }
}
