//! The convolution's entry points: differentiable and inference
//! functions that run our op on CPU tensors and candle's elsewhere, and the
//! [`Conv2d`] layer.

use super::op::*;
use super::*;
use candle_core::Tensor;

/// `x: B×C×H×W`, `kernel: O×C×kh×kw` → `B×O×H'×W'`, differentiable in
/// both. CPU tensors of f32 or f64 run our kernels; anything else falls
/// back to candle's convolution.
pub fn conv2d(x: &Tensor, kernel: &Tensor, p: ConvParams) -> Result<Tensor> {
    if !ours(x) {
        return x.conv2d(kernel, p.padding, p.stride, p.dilation, 1);
    }
    x.contiguous()?
        .apply_op2(&kernel.contiguous()?, Conv2dOp(p))
}

/// `conv2d(x, kernel) + bias` (one bias per output channel) as one
/// differentiable op, with exactly the values of the two separate steps.
pub fn conv2d_bias(x: &Tensor, kernel: &Tensor, bias: &Tensor, p: ConvParams) -> Result<Tensor> {
    if !ours(x) || bias.dtype() != x.dtype() {
        let y = conv2d(x, kernel, p)?;
        return y.broadcast_add(&bias.reshape((1, bias.dim(0)?, 1, 1))?);
    }
    x.contiguous()?
        .apply_op3(&kernel.contiguous()?, &bias.contiguous()?, Conv2dBiasOp(p))
}

/// Whether our kernels run on `x`: a CPU tensor of f32 or f64, and this
/// thread's [`crate::Kernels`] take them.
pub fn ours(x: &Tensor) -> bool {
    x.device().is_cpu()
        && matches!(x.dtype(), candle_core::DType::F32 | candle_core::DType::F64)
        && crate::kernels().ours
}

/// `relu?(conv2d(x, kernel) + bias)` for inference: one op, no autograd,
/// exactly the values of the three separate steps.
pub fn conv2d_eval(
    x: &Tensor,
    kernel: &Tensor,
    bias: Option<&Tensor>,
    p: ConvParams,
    relu: bool,
) -> Result<Tensor> {
    conv2d_eval_residual(x, kernel, bias, None, p, relu)
}

/// `relu?(y + skip)` from differentiable ops: the end of the layers whose
/// inference runs in one pass.
pub fn add_relu(y: Tensor, skip: Option<&Tensor>, relu: bool) -> Result<Tensor> {
    let y = match skip {
        Some(s) => (y + s)?,
        None => y,
    };
    if relu {
        y.relu()
    } else {
        Ok(y)
    }
}

/// `relu?(conv2d(x, kernel) + bias + skip)` for inference: one op, no
/// autograd, exactly the values of the separate steps in that order.
pub fn conv2d_eval_residual(
    x: &Tensor,
    kernel: &Tensor,
    bias: Option<&Tensor>,
    skip: Option<&Tensor>,
    p: ConvParams,
    relu: bool,
) -> Result<Tensor> {
    if !ours(x) {
        let y = conv2d(x, kernel, p)?;
        let y = match bias {
            Some(b) => y.broadcast_add(&b.reshape((1, b.dim(0)?, 1, 1))?)?,
            None => y,
        };
        return add_relu(y, skip, relu);
    }
    let bias = match bias {
        Some(b) => Some(b.to_dtype(candle_core::DType::F64)?.to_vec1::<f64>()?),
        None => None,
    };
    let op = Conv2dEvalOp { p, bias, relu };
    let (x, kernel) = (x.contiguous()?, kernel.contiguous()?);
    match skip {
        Some(s) => x.apply_op3_no_bwd(&kernel, &s.contiguous()?, &Conv2dEvalResidualOp(op)),
        None => x.apply_op2_no_bwd(&kernel, &op),
    }
}

/// A convolution layer with the state-dict names of `nn.Conv2d`
/// (`weight`, `bias`), running on [`conv2d`].
#[derive(Debug, Clone)]
pub struct Conv2d {
    weight: Tensor,
    bias: Option<Tensor>,
    params: ConvParams,
}

impl Conv2d {
    pub fn new(weight: Tensor, bias: Option<Tensor>, params: ConvParams) -> Self {
        Conv2d {
            weight,
            bias,
            params,
        }
    }

    pub fn weight(&self) -> &Tensor {
        &self.weight
    }

    pub fn params(&self) -> ConvParams {
        self.params
    }
}

impl Conv2d {
    /// `relu?(conv(x) + bias + skip)`: in one pass over the output when
    /// nothing needs a gradient (inference on plain weights), else from
    /// the differentiable ops; the same values either way.
    pub fn forward_then(&self, x: &Tensor, skip: Option<&Tensor>, relu: bool) -> Result<Tensor> {
        let mut ts = vec![x, &self.weight];
        ts.extend(self.bias.as_ref());
        ts.extend(skip);
        if crate::inference(&ts) {
            return conv2d_eval_residual(
                x,
                &self.weight,
                self.bias.as_ref(),
                skip,
                self.params,
                relu,
            );
        }
        add_relu(candle_core::Module::forward(self, x)?, skip, relu)
    }
}

impl candle_core::Module for Conv2d {
    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        match &self.bias {
            Some(b) => conv2d_bias(x, &self.weight, b, self.params),
            None => conv2d(x, &self.weight, self.params),
        }
    }
}

/// A [`Conv2d`] whose variables come from `vb` (`weight`, and `bias` when
/// `bias` is set), with candle's default initial values (replaced by
/// [`crate::init::seeded_init`] for training).
pub fn conv2d_layer(
    cin: usize,
    cout: usize,
    k: usize,
    params: ConvParams,
    bias: bool,
    vb: candle_nn::VarBuilder,
) -> Result<Conv2d> {
    let fan_in = (cin * k * k) as f64;
    let bound = 1.0 / fan_in.sqrt();
    let weight = vb.get_with_hints(
        (cout, cin, k, k),
        "weight",
        candle_nn::init::DEFAULT_KAIMING_NORMAL,
    )?;
    let bias = if bias {
        Some(vb.get_with_hints(
            cout,
            "bias",
            candle_nn::Init::Uniform {
                lo: -bound,
                up: bound,
            },
        )?)
    } else {
        None
    };
    Ok(Conv2d::new(weight, bias, params))
}
