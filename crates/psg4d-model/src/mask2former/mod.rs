//! The Mask2Former head: pixel decoder, masked-attention transformer
//! decoder, matcher, criterion, and point sampling for mask supervision.

pub mod criterion;
pub mod matcher;
pub mod ms_deform_attn;
pub mod pixel_decoder;
pub mod point_sample;
pub mod transformer_decoder;
