//! The convolution as candle custom ops: forward, inference (bias, ReLU,
//! residual fused), with bias, and their gradients.

use super::*;
use candle_core::{CpuStorage, CustomOp1, CustomOp2, CustomOp3, Layout, Result, Shape, Tensor};
use rayon::prelude::*;

/// The forward op: `(input, kernel) → output`.
pub(super) struct Conv2dOp(pub(super) ConvParams);

/// Inference only (no backward): `(input, kernel) → relu?(output + bias)`
/// in one pass over the output.
pub(super) struct Conv2dEvalOp {
    pub(super) p: ConvParams,
    pub(super) bias: Option<Vec<f64>>,
    pub(super) relu: bool,
}

impl Conv2dEvalOp {
    fn epilogue(&self) -> Epilogue<'_> {
        Epilogue {
            bias: self.bias.as_deref(),
            relu: self.relu,
        }
    }
}

impl CustomOp2 for Conv2dEvalOp {
    fn name(&self) -> &'static str {
        "psg4d-conv2d-eval"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        run_forward(self.name(), (s1, l1), (s2, l2), self.p, &self.epilogue())
    }
}

/// Inference with a residual (no backward): `(input, kernel, skip) →
/// relu?(output + bias + skip)` in one pass over the output.
pub(super) struct Conv2dEvalResidualOp(pub(super) Conv2dEvalOp);

impl CustomOp3 for Conv2dEvalResidualOp {
    fn name(&self) -> &'static str {
        "psg4d-conv2d-eval-residual"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
        s3: &CpuStorage,
        l3: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let name = self.name();
        let g = Geom::new(l1.dims(), l2.dims(), self.0.p)?;
        if self.0.bias.as_ref().is_some_and(|b| b.len() != g.cout) {
            candle_core::bail!("{name}: a bias per output channel ({}) expected", g.cout);
        }
        if l3.dims() != g.out_dims() {
            candle_core::bail!(
                "{name}: residual {:?}, expected the output's shape {:?}",
                l3.dims(),
                g.out_dims()
            );
        }
        let epi = self.0.epilogue();
        let out = crate::dispatch3(
            name,
            (s1, l1),
            (s2, l2),
            (s3, l3),
            |x, k, r| forward(x, k, &g, &epi, Some(r)),
            |x, k, r| forward(x, k, &g, &epi, Some(r)),
        )?;
        Ok((out, Shape::from(&g.out_dims())))
    }
}

/// The forward pass of both ops on candle's storages.
pub(super) fn run_forward(
    name: &str,
    (s1, l1): (&CpuStorage, &Layout),
    (s2, l2): (&CpuStorage, &Layout),
    p: ConvParams,
    epi: &Epilogue,
) -> Result<(CpuStorage, Shape)> {
    let g = Geom::new(l1.dims(), l2.dims(), p)?;
    if epi.bias.is_some_and(|b| b.len() != g.cout) {
        candle_core::bail!("{name}: a bias per output channel ({}) expected", g.cout);
    }
    let out = dispatch(
        name,
        s1,
        l1,
        s2,
        l2,
        |x, k| forward(x, k, &g, epi, None),
        |x, k| forward(x, k, &g, epi, None),
    )?;
    Ok((out, Shape::from((g.b, g.cout, g.oh, g.ow))))
}

impl CustomOp2 for Conv2dOp {
    fn name(&self) -> &'static str {
        "psg4d-conv2d"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        run_forward(self.name(), (s1, l1), (s2, l2), self.0, &NONE)
    }

    fn bwd(
        &self,
        x: &Tensor,
        k: &Tensor,
        _res: &Tensor,
        dy: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>)> {
        grads(self.0, x, k, &dy.contiguous()?)
    }
}

/// `(dX, dW)` of a convolution from its output's gradient (contiguous),
/// each only where the graph needs it: an input image or a frozen kernel
/// (no variable behind it) gets none, which skips that GEMM (and the
/// col2im of the input gradient) and candle's accumulation of it.
pub(super) fn grads(
    p: ConvParams,
    x: &Tensor,
    k: &Tensor,
    dy: &Tensor,
) -> Result<(Option<Tensor>, Option<Tensor>)> {
    let dx = if x.track_op() {
        Some(dy.apply_op2_no_bwd(
            k,
            &InputGrad {
                p,
                x_dims: x.dims().to_vec(),
            },
        )?)
    } else {
        None
    };
    let dk = if k.track_op() {
        Some(x.apply_op2_no_bwd(
            dy,
            &KernelGrad {
                p,
                k_dims: k.dims().to_vec(),
            },
        )?)
    } else {
        None
    };
    Ok((dx, dk))
}

/// The forward op with a bias: `(input, kernel, bias) → output + bias`,
/// the bias added in the output pass (no broadcast node, so no separate
/// pass forward and no reduction and gradient copy backward).
pub(super) struct Conv2dBiasOp(pub(super) ConvParams);

impl CustomOp3 for Conv2dBiasOp {
    fn name(&self) -> &'static str {
        "psg4d-conv2d-bias"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
        s3: &CpuStorage,
        l3: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let bias: Vec<f64> = match s3 {
            CpuStorage::F32(v) => crate::contiguous(v, l3, self.name())?
                .iter()
                .map(|&b| b as f64)
                .collect(),
            CpuStorage::F64(v) => crate::contiguous(v, l3, self.name())?.to_vec(),
            _ => candle_core::bail!("{}: expected an f32 or f64 bias", self.name()),
        };
        let epi = Epilogue {
            bias: Some(&bias),
            relu: false,
        };
        run_forward(self.name(), (s1, l1), (s2, l2), self.0, &epi)
    }

    fn bwd(
        &self,
        x: &Tensor,
        k: &Tensor,
        bias: &Tensor,
        _res: &Tensor,
        dy: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let dy = dy.contiguous()?;
        let (dx, dk) = grads(self.0, x, k, &dy)?;
        let db = if bias.track_op() {
            Some(dy.apply_op1_no_bwd(&BiasGrad)?)
        } else {
            None
        };
        Ok((dx, dk, db))
    }
}

/// `dY (B×C×H×W) → dBias (C)`: each channel's sum (in f64), over channels
/// in parallel.
pub(super) struct BiasGrad;

pub(super) fn channel_sums<T: Float>(dy: &[T], dims: &[usize]) -> Vec<T> {
    let (b, c) = (dims[0], dims[1]);
    let hw: usize = dims[2..].iter().product();
    (0..c)
        .into_par_iter()
        .map(|ch| {
            let mut s = 0f64;
            for bi in 0..b {
                for &v in &dy[(bi * c + ch) * hw..(bi * c + ch + 1) * hw] {
                    s += v.to_f64();
                }
            }
            T::of_f64(s)
        })
        .collect()
}

impl CustomOp1 for BiasGrad {
    fn name(&self) -> &'static str {
        "psg4d-conv2d-bias-grad"
    }

    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> Result<(CpuStorage, Shape)> {
        let dims = l.dims();
        if dims.len() < 2 {
            candle_core::bail!("{}: expected B×C×…, got {dims:?}", self.name());
        }
        let out = match s {
            CpuStorage::F32(v) => {
                f32::storage(channel_sums(crate::contiguous(v, l, self.name())?, dims))
            }
            CpuStorage::F64(v) => {
                f64::storage(channel_sums(crate::contiguous(v, l, self.name())?, dims))
            }
            _ => candle_core::bail!("{}: expected f32 or f64", self.name()),
        };
        Ok((out, Shape::from(dims[1])))
    }
}

/// `(dY, kernel) → dX`.
pub(super) struct InputGrad {
    p: ConvParams,
    x_dims: Vec<usize>,
}

impl CustomOp2 for InputGrad {
    fn name(&self) -> &'static str {
        "psg4d-conv2d-input-grad"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let g = Geom::new(&self.x_dims, l2.dims(), self.p)?;
        g.check_output(l1.dims())?;
        let out = dispatch(
            self.name(),
            s1,
            l1,
            s2,
            l2,
            |dy, k| backward_input(dy, k, &g),
            |dy, k| backward_input(dy, k, &g),
        )?;
        Ok((out, Shape::from(self.x_dims.clone())))
    }
}

/// `(input, dY) → dW`.
pub(super) struct KernelGrad {
    p: ConvParams,
    k_dims: Vec<usize>,
}

impl CustomOp2 for KernelGrad {
    fn name(&self) -> &'static str {
        "psg4d-conv2d-kernel-grad"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let g = Geom::new(l1.dims(), &self.k_dims, self.p)?;
        g.check_output(l2.dims())?;
        let out = dispatch(
            self.name(),
            s1,
            l1,
            s2,
            l2,
            |x, dy| backward_kernel(x, dy, &g),
            |x, dy| backward_kernel(x, dy, &g),
        )?;
        Ok((out, Shape::from(self.k_dims.clone())))
    }
}
