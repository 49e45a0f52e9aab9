//! The Mask2Former head: pixel decoder, masked-attention transformer
//! decoder, matcher and criterion.

pub mod criterion;
pub mod matcher;
pub mod ms_deform_attn;
pub mod pixel_decoder;
pub mod transformer_decoder;
