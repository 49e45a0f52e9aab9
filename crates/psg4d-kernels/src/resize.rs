//! Nearest-neighbour 2× upsampling cropped to a size, as the FPN's
//! top-down path needs: one parallel copy for inference, instead of
//! candle's per-element `upsample_nearest2d` and a `narrow` (which is
//! what runs whenever a gradient is needed).

use super::conv::Float;
use candle_core::{CpuStorage, CustomOp1, Layout, Result, Shape, Tensor};
use rayon::prelude::*;

struct Nearest2x {
    h: usize,
    w: usize,
}

impl CustomOp1 for Nearest2x {
    fn name(&self) -> &'static str {
        "psg4d-nearest-2x"
    }

    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> Result<(CpuStorage, Shape)> {
        let name = self.name();
        let [b, c, h, w] = super::dims4(l, name)?;
        let (oh, ow) = (self.h, self.w);
        if oh > 2 * h || ow > 2 * w {
            candle_core::bail!("{name}: {oh}×{ow} is larger than twice {h}×{w}");
        }
        fn run<T: Float>(x: &[T], (h, w): (usize, usize), (oh, ow): (usize, usize)) -> Vec<T> {
            let mut out = vec![T::default(); x.len() / (h * w) * oh * ow];
            out.par_chunks_mut(oh * ow).enumerate().for_each(|(p, o)| {
                let plane = &x[p * h * w..(p + 1) * h * w];
                for (y, row) in o.chunks_exact_mut(ow).enumerate() {
                    let src = &plane[(y / 2) * w..(y / 2 + 1) * w];
                    for (xo, v) in row.iter_mut().enumerate() {
                        *v = src[xo / 2];
                    }
                }
            });
            out
        }
        let out = super::dispatch1(
            name,
            (s, l),
            |x| run(x, (h, w), (oh, ow)),
            |x| run(x, (h, w), (oh, ow)),
        )?;
        Ok((out, Shape::from((b, c, oh, ow))))
    }
}

/// `x` (`B×C×H×W`) upsampled 2× by repeating each pixel, keeping the top
/// left `h×w` (at most `2H×2W`).
pub fn nearest_2x(x: &Tensor, h: usize, w: usize) -> Result<Tensor> {
    if !super::inference(&[x]) {
        let up = x.upsample_nearest2d(x.dim(2)? * 2, x.dim(3)? * 2)?;
        return if (up.dim(2)?, up.dim(3)?) == (h, w) {
            Ok(up)
        } else {
            up.narrow(2, 0, h)?.narrow(3, 0, w)
        };
    }
    x.contiguous()?.apply_op1_no_bwd(&Nearest2x { h, w })
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::{Device, Var};

    /// The copy equals candle's upsample and crop, for an odd crop and an
    /// exact one; with a gradient needed, candle's ops run (and train).
    #[test]
    fn equals_candles_upsample_and_crop() {
        let x = Tensor::randn(0f32, 1.0, (2, 3, 4, 5), &Device::Cpu).unwrap();
        for (h, w) in [(7, 10), (8, 9), (8, 10)] {
            let ours = nearest_2x(&x, h, w).unwrap();
            let want = x
                .upsample_nearest2d(8, 10)
                .unwrap()
                .narrow(2, 0, h)
                .unwrap()
                .narrow(3, 0, w)
                .unwrap();
            let v = |t: &Tensor| -> Vec<f32> { t.flatten_all().unwrap().to_vec1().unwrap() };
            assert_eq!(ours.dims(), &[2, 3, h, w]);
            assert_eq!(v(&ours), v(&want));
        }
        let var = Var::from_tensor(&x).unwrap();
        let y = nearest_2x(var.as_tensor(), 7, 10).unwrap();
        let g = y.sum_all().unwrap().backward().unwrap();
        assert!(g.get(&var).is_some());
        let e = nearest_2x(&x, 9, 10).unwrap_err();
        assert!(
            e.to_string().contains("9×10 is larger than twice 4×5"),
            "{e}"
        );
    }
}
