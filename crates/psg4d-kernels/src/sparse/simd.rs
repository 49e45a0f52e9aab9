//! Single-precision sparse convolution for narrow layers, with AVX-512.
//!
//! With 16 or 32 output channels each offset's GEMM is too small to pay
//! for its packing (16 channels: 23–27 % of the GEMM ceiling). At 64 the
//! GEMM per offset is faster again (`benches/sparse.rs`: 91 % of the
//! ceiling against 59 % here), so these kernels stop at 32. Here each output
//! row's accumulators stay in registers over all its active offsets: for
//! every input channel, one broadcast of the input value and one fused
//! multiply-add per 16 output channels, the weights read from cache. The
//! input channels are split over `P` partial sums, so that `P · N`
//! independent FMA chains hide the instruction's latency.
//!
//! Where most of a row's offsets are empty (the 2³ rule books of strided
//! and inverse layers: 1–4 of 8 active), a third kernel walks each
//! offset's pair list instead, with that offset's 16 × 16 weight tile in
//! registers, so no time goes to empty entries.
//!
//! The same loop computes the weight gradient with the roles swapped: the
//! `cin × cout` gradient of one offset sits in registers (in row groups),
//! and every pair adds one outer product `x_iᵀ · dy_o`.

use super::coords::NONE;

/// Whether [`rows`] and [`weight_rows`] run here for `cout` output
/// channels: 16 or 32, on a CPU with AVX-512F.
pub fn available(cout: usize) -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        (cout == 16 || cout == 32) && std::arch::is_x86_feature_detected!("avx512f")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        let _ = cout;
        false
    }
}

/// `block (n × cout) += Σ_t x[entries[r·volume + t]] · w_t` for the `n`
/// rows of a block, `w_t` the `cin × cout` row-major block `t` of `w`.
/// Callers pass a zeroed block (the row-accumulator kernel overwrites it
/// with the sum; the weight-tile kernel adds into it) and check
/// [`available`] first.
pub fn rows(block: &mut [f32], x: &[f32], cin: usize, w: &[f32], entries: &[u32], volume: usize) {
    let cout = w.len() / (volume * cin).max(1);
    assert!(available(cout) && block.len() * volume == entries.len() * cout);
    assert!(w.len() == volume * cin * cout);
    #[cfg(target_arch = "x86_64")]
    // SAFETY: AVX-512F is present (`available`), the asserts size every
    // slice, and each index read from `entries` is bounds-checked against
    // `x` below.
    unsafe {
        // Weight tiles in registers pay off where rows have many active
        // offsets (sub-manifold 3³ and larger); with the 8 offsets of a
        // strided or inverse 2³ rule book, of which 1–4 are active, the
        // row accumulators are faster (`benches/sparse.rs`).
        match (cout, cin.is_multiple_of(16) && volume >= 27) {
            (16, true) => x86::weights_in_registers::<1>(block, x, cin, w, entries, volume),
            (_, true) => x86::weights_in_registers::<2>(block, x, cin, w, entries, volume),
            (16, false) => x86::rows::<1, 8>(block, x, cin, w, entries, volume),
            _ => x86::rows::<2, 4>(block, x, cin, w, entries, volume),
        }
    }
}

/// Whether [`pair_rows`] runs for these widths: [`available`] for `cout`,
/// and `cin` a multiple of 16.
pub fn pairs_available(cin: usize, cout: usize) -> bool {
    available(cout) && cin.is_multiple_of(16) && cin > 0
}

/// `block (n × cout) += Σ_t Σ_{(o, i) ∈ pairs[t]} x_i · w_t` at row
/// `o − r0`, for pair lists already cut to the block's output rows
/// `r0 .. r0 + n`. Callers check [`pairs_available`] first.
pub fn pair_rows(
    block: &mut [f32],
    r0: usize,
    x: &[f32],
    cin: usize,
    w: &[f32],
    pairs: &[&[(u32, u32)]],
) {
    let volume = pairs.len();
    let cout = w.len() / (volume * cin).max(1);
    assert!(pairs_available(cin, cout) && w.len() == volume * cin * cout);
    let n = block.len() / cout;
    let n_in = x.len() / cin;
    for list in pairs {
        for &(o, i) in *list {
            assert!(
                (o as usize).wrapping_sub(r0) < n && (i as usize) < n_in,
                "sparse pair ({o}, {i}) outside rows {r0}..{} of {n_in} inputs",
                r0 + n
            );
        }
    }
    #[cfg(target_arch = "x86_64")]
    // SAFETY: AVX-512F is present (`pairs_available`); every pair was
    // checked above to address a row of `block` and of `x`, whose widths
    // are `cout` and `cin` (a multiple of 16).
    unsafe {
        match cout {
            16 => x86::pairs_in_registers::<1>(block, r0, x, cin, w, pairs),
            _ => x86::pairs_in_registers::<2>(block, r0, x, cin, w, pairs),
        }
    }
}

/// `dw (cin × cout) += Σ_{(o, i) ∈ pairs} x_iᵀ · dy_o`. Callers check
/// [`available`] first.
pub fn weight_rows(dw: &mut [f32], x: &[f32], cin: usize, dy: &[f32], pairs: &[(u32, u32)]) {
    let cout = dw.len() / cin.max(1);
    assert!(available(cout) && dw.len() == cin * cout);
    #[cfg(target_arch = "x86_64")]
    // SAFETY: as for `rows`; pair indices are bounds-checked below.
    unsafe {
        match cout {
            16 => x86::weight_rows::<1, 16>(dw, x, cin, dy, pairs),
            _ => x86::weight_rows::<2, 8>(dw, x, cin, dy, pairs),
        }
    }
}

#[cfg(target_arch = "x86_64")]
mod x86 {
    use super::NONE;
    use std::arch::x86_64::*;

    /// How many pairs ahead the pair-list kernels prefetch the rows they
    /// gather (addresses by `wrapping_add`: a prefetch never faults, and
    /// the row is bounds-checked when its turn comes). An A/B run in one
    /// process (alternating repetitions, 40 each, medians of three runs)
    /// on `benches/sparse.rs`'s strided and inverse layers: 2–10 % faster
    /// with it.
    const AHEAD: usize = 8;

    /// `N` registers of 16 output channels, `P` partial sums.
    #[target_feature(enable = "avx512f")]
    pub unsafe fn rows<const N: usize, const P: usize>(
        block: &mut [f32],
        x: &[f32],
        cin: usize,
        w: &[f32],
        entries: &[u32],
        volume: usize,
    ) {
        let cout = 16 * N;
        let main = cin - cin % P;
        for (r, out) in block.chunks_exact_mut(cout).enumerate() {
            let mut acc = [[_mm512_setzero_ps(); N]; P];
            for t in 0..volume {
                let i = entries[r * volume + t];
                if i == NONE {
                    continue;
                }
                let xr = &x[i as usize * cin..(i as usize + 1) * cin];
                let wt = w.as_ptr().add(t * cin * cout);
                let mut c = 0;
                while c < main {
                    for (k, a) in acc.iter_mut().enumerate() {
                        let b = _mm512_set1_ps(*xr.get_unchecked(c + k));
                        let wc = wt.add((c + k) * cout);
                        for (j, aj) in a.iter_mut().enumerate() {
                            *aj = _mm512_fmadd_ps(b, _mm512_loadu_ps(wc.add(16 * j)), *aj);
                        }
                    }
                    c += P;
                }
                for c in main..cin {
                    let b = _mm512_set1_ps(*xr.get_unchecked(c));
                    let wc = wt.add(c * cout);
                    for (j, aj) in acc[0].iter_mut().enumerate() {
                        *aj = _mm512_fmadd_ps(b, _mm512_loadu_ps(wc.add(16 * j)), *aj);
                    }
                }
            }
            for j in 0..N {
                let mut s = acc[0][j];
                for a in &acc[1..] {
                    s = _mm512_add_ps(s, a[j]);
                }
                _mm512_storeu_ps(out.as_mut_ptr().add(16 * j), s);
            }
        }
    }

    /// The 16 × 16 weight tile at `tile`: 16 rows `cout` apart.
    #[target_feature(enable = "avx512f")]
    #[inline]
    unsafe fn load_tile(tile: *const f32, cout: usize) -> [__m512; 16] {
        let mut wr = [_mm512_setzero_ps(); 16];
        for (c, r) in wr.iter_mut().enumerate() {
            *r = _mm512_loadu_ps(tile.add(c * cout));
        }
        wr
    }

    /// `out[0..16] += xr[0..16] · wr`: 16 broadcasts and FMAs over two
    /// chains, one load and one store of the output.
    #[target_feature(enable = "avx512f")]
    #[inline]
    unsafe fn add_tile_product(out: *mut f32, xr: *const f32, wr: &[__m512; 16]) {
        let mut a = _mm512_loadu_ps(out);
        let mut b = _mm512_setzero_ps();
        for c in (0..16).step_by(2) {
            a = _mm512_fmadd_ps(_mm512_set1_ps(*xr.add(c)), wr[c], a);
            b = _mm512_fmadd_ps(_mm512_set1_ps(*xr.add(c + 1)), wr[c + 1], b);
        }
        _mm512_storeu_ps(out, _mm512_add_ps(a, b));
    }

    /// For input widths that are multiples of 16: per 16 output channels,
    /// 16 input channels and offset, that 16 × 16 weight tile sits in
    /// registers while every row of the block with a neighbour at the
    /// offset adds its product: one load and one store of the row's 16
    /// outputs, 16 broadcasts and 16 FMAs. The block's output (256 rows)
    /// stays in L1; successive rows are independent, so their FMA chains
    /// overlap.
    #[target_feature(enable = "avx512f")]
    pub unsafe fn weights_in_registers<const S: usize>(
        block: &mut [f32],
        x: &[f32],
        cin: usize,
        w: &[f32],
        entries: &[u32],
        volume: usize,
    ) {
        let cout = 16 * S;
        let n = block.len() / cout;
        for s in 0..S {
            for c0 in (0..cin).step_by(16) {
                for t in 0..volume {
                    let wr = load_tile(w.as_ptr().add(t * cin * cout + c0 * cout + 16 * s), cout);
                    for r in 0..n {
                        let i = entries[r * volume + t];
                        if i == NONE {
                            continue;
                        }
                        let at = i as usize * cin + c0;
                        let xr = &x[at..at + 16];
                        add_tile_product(
                            block.as_mut_ptr().add(r * cout + 16 * s),
                            xr.as_ptr(),
                            &wr,
                        );
                    }
                }
            }
        }
    }

    /// As [`weights_in_registers`], but each offset's tile visits only
    /// the rows in its pair list: no scan over inactive entries, which
    /// with the 8 offsets of a 2³ rule book are half or more of them.
    #[target_feature(enable = "avx512f")]
    pub unsafe fn pairs_in_registers<const S: usize>(
        block: &mut [f32],
        r0: usize,
        x: &[f32],
        cin: usize,
        w: &[f32],
        pairs: &[&[(u32, u32)]],
    ) {
        let cout = 16 * S;
        for s in 0..S {
            for c0 in (0..cin).step_by(16) {
                for (t, list) in pairs.iter().enumerate() {
                    if list.is_empty() {
                        continue;
                    }
                    let wr = load_tile(w.as_ptr().add(t * cin * cout + c0 * cout + 16 * s), cout);
                    for (p, &(o, i)) in list.iter().enumerate() {
                        if let Some(&(_, ahead)) = list.get(p + AHEAD) {
                            _mm_prefetch::<_MM_HINT_T0>(
                                x.as_ptr().wrapping_add(ahead as usize * cin + c0) as *const i8,
                            );
                        }
                        add_tile_product(
                            block.as_mut_ptr().add((o as usize - r0) * cout + 16 * s),
                            x.as_ptr().add(i as usize * cin + c0),
                            &wr,
                        );
                    }
                }
            }
        }
    }

    /// Rows of `dw` in groups of `G`, so `G · N` accumulators fit the 32
    /// registers (16 of them: each pass over the pairs reloads the output
    /// gradients, so the fewer passes the better). The last `cin % G` rows
    /// go one at a time.
    #[target_feature(enable = "avx512f")]
    pub unsafe fn weight_rows<const N: usize, const G: usize>(
        dw: &mut [f32],
        x: &[f32],
        cin: usize,
        dy: &[f32],
        pairs: &[(u32, u32)],
    ) {
        let mut c0 = 0;
        while c0 + G <= cin {
            weight_group::<N, G>(dw, x, cin, c0, dy, pairs);
            c0 += G;
        }
        while c0 < cin {
            weight_group::<N, 1>(dw, x, cin, c0, dy, pairs);
            c0 += 1;
        }
    }

    /// Rows `c0 .. c0 + G` of `dw`. `G` is a constant, so the compiler
    /// unrolls the group and keeps its accumulators in registers (with a
    /// run-time group size they went to the stack: a load and a store
    /// around every FMA).
    #[target_feature(enable = "avx512f")]
    unsafe fn weight_group<const N: usize, const G: usize>(
        dw: &mut [f32],
        x: &[f32],
        cin: usize,
        c0: usize,
        dy: &[f32],
        pairs: &[(u32, u32)],
    ) {
        let cout = 16 * N;
        let mut acc = [[_mm512_setzero_ps(); N]; G];
        for (p, &(o, i)) in pairs.iter().enumerate() {
            if let Some(&(ao, ai)) = pairs.get(p + AHEAD) {
                _mm_prefetch::<_MM_HINT_T0>(
                    dy.as_ptr().wrapping_add(ao as usize * cout) as *const i8
                );
                _mm_prefetch::<_MM_HINT_T0>(
                    x.as_ptr().wrapping_add(ai as usize * cin + c0) as *const i8
                );
            }
            let (o, i) = (o as usize, i as usize);
            let xr = &x[i * cin + c0..i * cin + c0 + G];
            let d = &dy[o * cout..(o + 1) * cout];
            let mut dv = [_mm512_setzero_ps(); N];
            for (j, v) in dv.iter_mut().enumerate() {
                *v = _mm512_loadu_ps(d.as_ptr().add(16 * j));
            }
            for (a, &xv) in acc.iter_mut().zip(xr) {
                let b = _mm512_set1_ps(xv);
                for (aj, &v) in a.iter_mut().zip(&dv) {
                    *aj = _mm512_fmadd_ps(b, v, *aj);
                }
            }
        }
        for (k, a) in acc.iter().enumerate() {
            let row = dw.as_mut_ptr().add((c0 + k) * cout);
            for (j, &aj) in a.iter().enumerate() {
                let p = row.add(16 * j);
                _mm512_storeu_ps(p, _mm512_add_ps(_mm512_loadu_ps(p), aj));
            }
        }
    }
}
