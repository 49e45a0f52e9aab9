//! Convolution + batch norm in training mode, optionally + a residual and a
//! ReLU, as one differentiable op: `relu?(bn(conv(x, W)) [+ skip])`.
//!
//! Why: composed from separate ops, every ResNet layer puts about six
//! nodes into candle's graph (convolution, batch norm, the narrows of its
//! packed output, the residual add, the ReLU). candle's `backward` gives
//! each node's argument a fresh zero tensor and adds the gradient onto it,
//! and its ReLU backward is four more full passes, so a layer costs about
//! fifteen passes over its activation besides the two GEMMs. Here the
//! backward is one pass for the ReLU mask, the batch norm's two, and the
//! convolution's GEMMs, and candle accumulates one gradient per argument.
//!
//! The values are those of the separate ops: the convolution's output `z`
//! is normalised with the batch statistics (accumulated in f64), rounded
//! to the element type, then the residual is added and the ReLU applied,
//! in the same order. The ReLU's gradient passes where the output is
//! positive (PyTorch's rule; candle's passes at exactly zero too).
//!
//! Arguments: `x`, the parameters packed as `[W (flattened), γ, β]` (one
//! `cat` node, whose backward splits the small gradient), and the residual
//! when there is one. The op keeps `z` and the batch statistics for its
//! backward (which so needs no pass to compute them again) and for the
//! caller's running statistics.

use super::conv::{self, ConvParams, Float, Geom};
use super::norm;
use candle_core::{
    backend::BackendStorage, CpuStorage, CustomOp2, CustomOp3, Layout, Result, Shape, Tensor,
};
use rayon::prelude::*;
use std::sync::{Arc, Mutex};

/// What the forward pass leaves for the backward one.
struct Saved {
    /// The convolution's output, before the batch norm.
    z: Tensor,
    /// Its per-channel statistics.
    stats: Stats,
}

/// Per-channel batch mean and biased variance of the last forward pass.
pub type Stats = Vec<(f64, f64)>;

struct ConvBnOp {
    p: ConvParams,
    w_dims: [usize; 4],
    eps: f64,
    relu: bool,
    saved: Mutex<Option<Saved>>,
    stats: Arc<Mutex<Stats>>,
}

fn elements<'a, T: Float>(s: &'a CpuStorage, l: &Layout, what: &str) -> Result<&'a [T]> {
    match T::elements(s) {
        Some(v) => super::contiguous(v, l, what),
        None => candle_core::bail!(
            "conv + batch norm: {what} is {:?}, expected the input's type",
            s.dtype()
        ),
    }
}

impl ConvBnOp {
    fn split<'a, T>(&self, params: &'a [T]) -> Result<(&'a [T], &'a [T], &'a [T])> {
        let nw: usize = self.w_dims.iter().product();
        let c = self.w_dims[0];
        if params.len() != nw + 2 * c {
            candle_core::bail!(
                "conv + batch norm: {} packed parameters, expected {} (kernel {:?}, γ and β of {c})",
                params.len(),
                nw + 2 * c,
                self.w_dims
            );
        }
        Ok((&params[..nw], &params[nw..nw + c], &params[nw + c..]))
    }

    fn forward<T: Float>(
        &self,
        (x, lx): (&CpuStorage, &Layout),
        (p, lp): (&CpuStorage, &Layout),
        skip: Option<(&CpuStorage, &Layout)>,
    ) -> Result<(CpuStorage, Shape)> {
        let x = elements::<T>(x, lx, "the input")?;
        let (w, gamma, beta) = self.split(elements::<T>(p, lp, "the parameters")?)?;
        let g = Geom::new(lx.dims(), &self.w_dims, self.p)?;
        let dims = g.out_dims();
        let skip = match skip {
            Some((s, l)) => {
                if l.dims() != dims {
                    candle_core::bail!(
                        "conv + batch norm: residual {:?}, expected the output's {dims:?}",
                        l.dims()
                    );
                }
                Some(elements::<T>(s, l, "the residual")?)
            }
            None => None,
        };
        let z = conv::forward(x, w, &g, &conv::NONE, None);
        let (c, hw) = (g.cout, g.ohw());
        let st = norm::stats(&z, g.b, c, hw);
        let mut y = vec![T::default(); z.len()];
        y.par_chunks_mut(hw).enumerate().for_each(|(plane, o)| {
            let ch = plane % c;
            let (mean, var) = st[ch];
            let scale = gamma[ch].to_f64() / (var + self.eps).sqrt();
            let shift = beta[ch].to_f64() - mean * scale;
            let r = plane * hw..(plane + 1) * hw;
            for (i, (o, &v)) in o.iter_mut().zip(&z[r.clone()]).enumerate() {
                let mut v = T::of_f64(v.to_f64() * scale + shift);
                if let Some(s) = skip {
                    v += s[r.start + i];
                }
                if self.relu && v.partial_cmp(&T::default()) != Some(std::cmp::Ordering::Greater) {
                    v = T::default();
                }
                *o = v;
            }
        });
        *self.stats.lock().expect("conv + batch norm statistics") = st.clone();
        *self.saved.lock().expect("conv + batch norm state") = Some(Saved {
            z: T::tensor(z, &dims)?,
            stats: st,
        });
        Ok((T::storage(y), Shape::from(dims.as_slice())))
    }

    fn run_forward(
        &self,
        x: (&CpuStorage, &Layout),
        p: (&CpuStorage, &Layout),
        skip: Option<(&CpuStorage, &Layout)>,
    ) -> Result<(CpuStorage, Shape)> {
        match x.0 {
            CpuStorage::F32(_) => self.forward::<f32>(x, p, skip),
            CpuStorage::F64(_) => self.forward::<f64>(x, p, skip),
            s => candle_core::bail!(
                "conv + batch norm: expected f32 or f64, got {:?}",
                s.dtype()
            ),
        }
    }

    /// `(dx, d[W, γ, β], dskip)`, each only where the graph needs it.
    fn backward<T: Float>(
        &self,
        x: &Tensor,
        params: &Tensor,
        y: &Tensor,
        dy: &Tensor,
        want_skip: bool,
    ) -> Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let (z, st) = match &*self.saved.lock().expect("conv + batch norm state") {
            Some(s) => (s.z.clone(), s.stats.clone()),
            None => candle_core::bail!("conv + batch norm: backward before forward"),
        };
        let dy = dy.contiguous()?;
        let (xs, lx) = x.storage_and_layout();
        let (ps, lp) = params.storage_and_layout();
        let (ys, ly) = y.storage_and_layout();
        let (ds, ld) = dy.storage_and_layout();
        let (zs, lz) = z.storage_and_layout();
        let (xs, ps, ys, ds, zs) = match (&*xs, &*ps, &*ys, &*ds, &*zs) {
            (
                candle_core::Storage::Cpu(a),
                candle_core::Storage::Cpu(b),
                candle_core::Storage::Cpu(c),
                candle_core::Storage::Cpu(d),
                candle_core::Storage::Cpu(e),
            ) => (a, b, c, d, e),
            _ => candle_core::bail!("conv + batch norm: expected CPU tensors"),
        };
        let xv = elements::<T>(xs, lx, "the input")?;
        let (w, gamma, _) = self.split(elements::<T>(ps, lp, "the parameters")?)?;
        let yv = elements::<T>(ys, ly, "the output")?;
        let dv = elements::<T>(ds, ld, "the output gradient")?;
        let zv = elements::<T>(zs, lz, "the saved output")?;
        let g = Geom::new(lx.dims(), &self.w_dims, self.p)?;
        let dims = g.out_dims();
        if ld.dims() != dims {
            candle_core::bail!(
                "conv + batch norm backward: output gradient {:?}, expected {dims:?}",
                ld.dims()
            );
        }
        // The gradient at the batch norm's output (and the residual's).
        let gz: std::borrow::Cow<[T]> = if self.relu {
            let mut m = vec![T::default(); dv.len()];
            m.par_chunks_mut(4096)
                .zip(dv.par_chunks(4096).zip(yv.par_chunks(4096)))
                .for_each(|(o, (d, y))| {
                    for ((o, &d), &y) in o.iter_mut().zip(d).zip(y) {
                        if y.partial_cmp(&T::default()) == Some(std::cmp::Ordering::Greater) {
                            *o = d;
                        }
                    }
                });
            m.into()
        } else {
            dv.into()
        };
        let (c, hw) = (g.cout, g.ohw());
        let all = norm::bn_backward_with(&st, zv, gamma, &gz, (g.b, c, hw), self.eps);
        let (dz, dgb) = all.split_at(zv.len());
        let dx = if x.track_op() {
            Some(T::tensor(conv::backward_input(dz, w, &g), x.dims())?)
        } else {
            None
        };
        let dp = if params.track_op() {
            let mut v = conv::backward_kernel(xv, dz, &g);
            v.extend_from_slice(dgb);
            Some(T::tensor(v, params.dims())?)
        } else {
            None
        };
        let dskip = if want_skip {
            Some(T::tensor(gz.into_owned(), &dims)?)
        } else {
            None
        };
        Ok((dx, dp, dskip))
    }

    fn run_backward(
        &self,
        x: &Tensor,
        params: &Tensor,
        y: &Tensor,
        dy: &Tensor,
        want_skip: bool,
    ) -> Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        match x.dtype() {
            candle_core::DType::F32 => self.backward::<f32>(x, params, y, dy, want_skip),
            candle_core::DType::F64 => self.backward::<f64>(x, params, y, dy, want_skip),
            d => candle_core::bail!("conv + batch norm: expected f32 or f64, got {d:?}"),
        }
    }
}

/// Without a residual: `(x, params)`.
struct Plain(ConvBnOp);

impl CustomOp2 for Plain {
    fn name(&self) -> &'static str {
        "psg4d-conv-bn"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        self.0.run_forward((s1, l1), (s2, l2), None)
    }

    fn bwd(
        &self,
        x: &Tensor,
        params: &Tensor,
        res: &Tensor,
        dy: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>)> {
        let (dx, dp, _) = self.0.run_backward(x, params, res, dy, false)?;
        Ok((dx, dp))
    }
}

/// With a residual: `(x, params, skip)`.
struct Residual(ConvBnOp);

impl CustomOp3 for Residual {
    fn name(&self) -> &'static str {
        "psg4d-conv-bn-add"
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
        self.0.run_forward((s1, l1), (s2, l2), Some((s3, l3)))
    }

    fn bwd(
        &self,
        x: &Tensor,
        params: &Tensor,
        skip: &Tensor,
        res: &Tensor,
        dy: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        self.0.run_backward(x, params, res, dy, skip.track_op())
    }
}

/// The training-mode layer: weights, batch-norm affine parameters, and
/// what to apply after the normalisation.
pub struct ConvBnTrain<'a> {
    pub weight: &'a Tensor,
    pub gamma: &'a Tensor,
    pub beta: &'a Tensor,
    pub params: ConvParams,
    pub eps: f64,
    pub relu: bool,
}

/// Whether [`conv_bn_train`] runs as one op on `x` (else the caller
/// composes the separate ops).
pub fn fused_on(x: &Tensor) -> bool {
    conv::ours(x) && crate::kernels().fused
}

/// `relu?(bn(conv(x, W)) [+ skip])` with batch statistics, as one op, and
/// those statistics (per channel: mean, biased variance) for the running
/// ones. `x` must satisfy [`fused_on`].
pub fn conv_bn_train(
    x: &Tensor,
    layer: &ConvBnTrain,
    skip: Option<&Tensor>,
) -> Result<(Tensor, Stats)> {
    let w_dims: [usize; 4] = layer.weight.dims().try_into().map_err(|_| {
        candle_core::Error::Msg("conv + batch norm: expected an O×C×kh×kw kernel".into())
    })?;
    let packed = Tensor::cat(&[&layer.weight.flatten_all()?, layer.gamma, layer.beta], 0)?
        .to_dtype(x.dtype())?;
    let stats = Arc::new(Mutex::new(Vec::new()));
    let op = ConvBnOp {
        p: layer.params,
        w_dims,
        eps: layer.eps,
        relu: layer.relu,
        saved: Mutex::new(None),
        stats: stats.clone(),
    };
    let x = x.contiguous()?;
    let y = match skip {
        Some(s) => x.apply_op3_arc(&packed, &s.contiguous()?, Arc::new(Box::new(Residual(op))))?,
        None => x.apply_op2_arc(&packed, Arc::new(Box::new(Plain(op))))?,
    };
    let st = std::mem::take(&mut *stats.lock().expect("conv + batch norm statistics"));
    Ok((y, st))
}
