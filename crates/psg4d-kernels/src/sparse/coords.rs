//! Active voxel sites: integer coordinates `(batch, x, y, z)`, a hash map
//! from a site to its row in the feature matrix, and the rule books that
//! say, for every output site and kernel offset, which input row feeds it.

use std::collections::HashMap;
use std::hash::{BuildHasherDefault, Hasher};
use std::sync::Arc;

/// Sites or a rule book that cannot be built, with the reason.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SparseError(pub String);

impl std::fmt::Display for SparseError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for SparseError {}

type Result<T> = std::result::Result<T, SparseError>;

/// One active site: `[batch, x, y, z]`, in voxels of the tensor's stride.
pub type Coord = [i32; 4];

/// The largest `|x|`, `|y|`, `|z|` a site may have, and the largest batch
/// index: coordinates are packed into one 64-bit key, 16 bits each.
pub const MAX_COORD: i32 = (1 << 15) - 1;

/// The marker of "no site" in a rule book's tables.
pub const NONE: u32 = u32::MAX;

/// Whether `c` fits a key: batch in `0..=MAX_COORD`, x, y, z within
/// `±MAX_COORD`.
fn in_range(c: Coord) -> bool {
    (0..=MAX_COORD).contains(&c[0]) && c[1..].iter().all(|v| v.abs() <= MAX_COORD)
}

fn key(c: Coord) -> u64 {
    let f = |v: i32| (v + (1 << 15)) as u64 & 0xffff;
    (f(c[0]) << 48) | (f(c[1]) << 32) | (f(c[2]) << 16) | f(c[3])
}

/// SplitMix64's finaliser over the packed key: the keys of neighbouring
/// sites differ in few bits, so the default SipHash is slower for nothing.
#[derive(Default)]
pub struct KeyHasher(u64);

impl Hasher for KeyHasher {
    fn finish(&self) -> u64 {
        let mut z = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }
    fn write(&mut self, bytes: &[u8]) {
        for &b in bytes {
            self.0 = (self.0 << 8) | b as u64;
        }
    }
    fn write_u64(&mut self, v: u64) {
        self.0 = v;
    }
}

type Map = HashMap<u64, u32, BuildHasherDefault<KeyHasher>>;

/// The active sites of a sparse tensor, in row order, with their index.
#[derive(Debug, Clone)]
pub struct Sites {
    coords: Vec<Coord>,
    map: Map,
}

impl Sites {
    /// Sites in the given row order. Errors on a duplicate site, on a
    /// coordinate outside `±MAX_COORD` or a batch index outside
    /// `0..=MAX_COORD`, and on more than `u32::MAX - 1` sites.
    pub fn new(coords: Vec<Coord>) -> Result<Sites> {
        if coords.len() >= NONE as usize {
            return Err(SparseError(format!(
                "sparse sites: at most {} sites, got {}",
                NONE - 1,
                coords.len()
            )));
        }
        let mut map = Map::with_capacity_and_hasher(coords.len(), Default::default());
        for (row, &c) in coords.iter().enumerate() {
            if !in_range(c) {
                return Err(SparseError(format!(
                    "sparse sites: site {row} is {c:?}; expected a batch index in 0..={MAX_COORD} and x, y, z within ±{MAX_COORD} (use a larger voxel size)"
                )));
            }
            if let Some(first) = map.insert(key(c), row as u32) {
                return Err(SparseError(format!(
                    "sparse sites: site {row} repeats site {first}, {c:?}"
                )));
            }
        }
        Ok(Sites { coords, map })
    }

    pub fn len(&self) -> usize {
        self.coords.len()
    }

    pub fn is_empty(&self) -> bool {
        self.coords.is_empty()
    }

    pub fn coords(&self) -> &[Coord] {
        &self.coords
    }

    /// The row of site `c`, if it is active.
    pub fn row(&self, c: Coord) -> Option<usize> {
        if !in_range(c) {
            return None;
        }
        self.map.get(&key(c)).map(|&r| r as usize)
    }

    /// The rule book of a submanifold convolution: output sites are these
    /// sites, and offsets run over a cube of odd edge `kernel` with
    /// `dilation`, x slowest and z fastest.
    pub fn submanifold(&self, kernel: usize, dilation: usize) -> Result<Rulebook> {
        if kernel.is_multiple_of(2) || dilation == 0 {
            return Err(SparseError(format!(
                "submanifold convolution: expected an odd kernel and a positive dilation, got kernel {kernel}, dilation {dilation}"
            )));
        }
        let r = (kernel / 2) as i32;
        let offsets: Vec<[i32; 3]> = cube(kernel)
            .map(|[a, b, c]| {
                [a as i32 - r, b as i32 - r, c as i32 - r].map(|v| v * dilation as i32)
            })
            .collect();
        let volume = offsets.len();
        let mut out_nbr = vec![NONE; self.len() * volume];
        for (o, c) in self.coords.iter().enumerate() {
            for (t, d) in offsets.iter().enumerate() {
                let n = [c[0], c[1] + d[0], c[2] + d[1], c[3] + d[2]];
                if let Some(i) = self.row(n) {
                    out_nbr[o * volume + t] = i as u32;
                }
            }
        }
        Ok(Rulebook::from_table(self.len(), volume, out_nbr))
    }

    /// The sites one level coarser and the rule book of a strided
    /// convolution whose kernel edge equals its stride `s` (the U-Net's
    /// down path): output site `o` reads the inputs `s·o + d` for `d` in
    /// `[0, s)³`, so every input feeds exactly one output. Output sites are
    /// in order of their first input.
    pub fn downsample(&self, s: usize) -> Result<(Sites, Rulebook)> {
        if s < 2 {
            return Err(SparseError(format!(
                "strided sparse convolution: expected a stride of at least 2, got {s}"
            )));
        }
        let si = s as i32;
        let mut coarse = Vec::new();
        let mut map = Map::with_capacity_and_hasher(self.len() / 2 + 1, Default::default());
        let volume = s * s * s;
        let mut pairs = Vec::with_capacity(self.len());
        for (i, c) in self.coords.iter().enumerate() {
            let o = [
                c[0],
                c[1].div_euclid(si),
                c[2].div_euclid(si),
                c[3].div_euclid(si),
            ];
            let d = [1, 2, 3].map(|a| c[a].rem_euclid(si) as usize);
            let t = (d[0] * s + d[1]) * s + d[2];
            let next = coarse.len() as u32;
            let row = *map.entry(key(o)).or_insert_with(|| {
                coarse.push(o);
                next
            });
            pairs.push((row, t, i as u32));
        }
        let mut out_nbr = vec![NONE; coarse.len() * volume];
        for (o, t, i) in pairs {
            out_nbr[o as usize * volume + t] = i;
        }
        let rules = Rulebook::from_table(self.len(), volume, out_nbr);
        Ok((
            Sites {
                coords: coarse,
                map,
            },
            rules,
        ))
    }
}

/// `[a, b, c]` over `[0, k)³`, the first slowest.
fn cube(k: usize) -> impl Iterator<Item = [usize; 3]> {
    (0..k * k * k).map(move |t| [t / (k * k), (t / k) % k, t % k])
}

/// Which input row feeds each output row under each kernel offset, and the
/// reverse: the gather tables of a sparse convolution's forward pass
/// (`out_nbr`), of its input gradient (`in_nbr`), and the pair lists of its
/// weight gradient.
#[derive(Debug, Clone)]
pub struct Rulebook {
    n_in: usize,
    n_out: usize,
    volume: usize,
    /// `n_out × volume`: the input row under offset `t`, or [`NONE`].
    out_nbr: Vec<u32>,
    /// `n_in × volume`: the output row that input row reads under offset
    /// `t`, or [`NONE`].
    in_nbr: Vec<u32>,
    /// Per offset, the `(output, input)` pairs, by output row.
    pairs: Vec<Vec<(u32, u32)>>,
    /// Per offset, the same pairs as `(input, output)`, by input row: the
    /// pair lists of the input gradient.
    rev_pairs: Vec<Vec<(u32, u32)>>,
}

impl Rulebook {
    fn from_table(n_in: usize, volume: usize, out_nbr: Vec<u32>) -> Rulebook {
        let n_out = out_nbr.len() / volume.max(1);
        let mut in_nbr = vec![NONE; n_in * volume];
        let mut pairs = vec![Vec::new(); volume];
        for o in 0..n_out {
            for t in 0..volume {
                let i = out_nbr[o * volume + t];
                if i != NONE {
                    in_nbr[i as usize * volume + t] = o as u32;
                    pairs[t].push((o as u32, i));
                }
            }
        }
        let mut rev_pairs = vec![Vec::new(); volume];
        for i in 0..n_in {
            for (t, rev) in rev_pairs.iter_mut().enumerate() {
                let o = in_nbr[i * volume + t];
                if o != NONE {
                    rev.push((i as u32, o));
                }
            }
        }
        Rulebook {
            n_in,
            n_out,
            volume,
            out_nbr,
            in_nbr,
            pairs,
            rev_pairs,
        }
    }

    /// The rule book of the transposed convolution: what the U-Net's up
    /// path (inverse convolution) runs on, from the down path's rules.
    pub fn transposed(&self) -> Rulebook {
        Rulebook {
            n_in: self.n_out,
            n_out: self.n_in,
            volume: self.volume,
            out_nbr: self.in_nbr.clone(),
            in_nbr: self.out_nbr.clone(),
            pairs: self.rev_pairs.clone(),
            rev_pairs: self.pairs.clone(),
        }
    }

    pub fn n_in(&self) -> usize {
        self.n_in
    }

    pub fn n_out(&self) -> usize {
        self.n_out
    }

    /// Kernel offsets (27 for a 3×3×3 kernel).
    pub fn volume(&self) -> usize {
        self.volume
    }

    /// `(input, output)` pairs over all offsets: the multiply-adds per
    /// channel pair, for throughput figures.
    pub fn pair_count(&self) -> usize {
        self.pairs.iter().map(Vec::len).sum()
    }

    pub fn out_nbr(&self) -> &[u32] {
        &self.out_nbr
    }

    pub fn in_nbr(&self) -> &[u32] {
        &self.in_nbr
    }

    pub fn pairs(&self, t: usize) -> &[(u32, u32)] {
        &self.pairs[t]
    }

    /// Per offset, the `(input, output)` pairs by input row.
    pub fn rev_pairs(&self) -> &[Vec<(u32, u32)>] {
        &self.rev_pairs
    }

    /// Per offset, the `(output, input)` pairs by output row.
    pub fn all_pairs(&self) -> &[Vec<(u32, u32)>] {
        &self.pairs
    }

    /// Shared, as the ops hold it.
    pub fn shared(self) -> Arc<Rulebook> {
        Arc::new(self)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sites_refuse_duplicates_and_out_of_range_coordinates() {
        let e = Sites::new(vec![[0, 1, 2, 3], [0, 4, 5, 6], [0, 1, 2, 3]]).unwrap_err();
        assert_eq!(
            e.to_string(),
            "sparse sites: site 2 repeats site 0, [0, 1, 2, 3]"
        );
        let e = Sites::new(vec![[0, 0, 40_000, 0]]).unwrap_err();
        assert_eq!(
            e.to_string(),
            "sparse sites: site 0 is [0, 0, 40000, 0]; expected a batch index in 0..=32767 and x, y, z within ±32767 (use a larger voxel size)"
        );
        assert!(Sites::new(vec![[-1, 0, 0, 0]]).is_err());
        let s = Sites::new(vec![[1, -32767, 32767, 0]]).unwrap();
        assert_eq!(s.row([1, -32767, 32767, 0]), Some(0));
        assert_eq!(s.row([0, -32767, 32767, 0]), None);
        assert_eq!(s.row([0, 90_000, 0, 0]), None);
    }

    #[test]
    fn submanifold_rules_list_the_active_neighbours_and_their_mirror() {
        // A row of three sites along x and one in another batch.
        let s = Sites::new(vec![[0, 0, 0, 0], [0, 1, 0, 0], [0, 2, 0, 0], [1, 1, 0, 0]]).unwrap();
        let r = s.submanifold(3, 1).unwrap();
        assert_eq!((r.n_in(), r.n_out(), r.volume()), (4, 4, 27));
        // Offset (dx, dy, dz) = (-1, 0, 0) is t = 0·9 + 1·3 + 1 = 4, the
        // centre is 13, (+1, 0, 0) is 22.
        let nbr = |o: usize, t: usize| r.out_nbr()[o * 27 + t];
        assert_eq!([nbr(1, 4), nbr(1, 13), nbr(1, 22)], [0, 1, 2]);
        assert_eq!([nbr(0, 4), nbr(2, 22), nbr(3, 4), nbr(3, 22)], [NONE; 4]);
        // 4 centres and 2 pairs each way along x.
        assert_eq!(r.pair_count(), 8);
        assert_eq!(r.pairs(22), &[(0, 1), (1, 2)]);
        assert_eq!(r.in_nbr()[27 + 22], 0, "input 1 feeds output 0 at +x");
        let e = s.submanifold(2, 1).unwrap_err().to_string();
        assert!(e.contains("odd kernel"), "{e}");
    }

    #[test]
    fn downsampling_groups_each_cube_and_its_transpose_scatters_back() {
        let s = Sites::new(vec![
            [0, 0, 0, 0],
            [0, 1, 1, 1],
            [0, -1, 0, 0],
            [0, 3, 0, 1],
        ])
        .unwrap();
        let (coarse, r) = s.downsample(2).unwrap();
        assert_eq!(
            coarse.coords(),
            &[[0, 0, 0, 0], [0, -1, 0, 0], [0, 1, 0, 0]]
        );
        assert_eq!(
            (r.n_in(), r.n_out(), r.volume(), r.pair_count()),
            (4, 3, 8, 4)
        );
        // (1,1,1) is offset 7 of (0,0,0); (-1,0,0) is offset (1,0,0) = 4 of
        // (-1,0,0); (3,0,1) is offset (1,0,1) = 5 of (1,0,0).
        assert_eq!(
            &r.out_nbr()[..8],
            &[0, NONE, NONE, NONE, NONE, NONE, NONE, 1]
        );
        assert_eq!(r.out_nbr()[8 + 4], 2);
        assert_eq!(r.out_nbr()[16 + 5], 3);
        let up = r.transposed();
        assert_eq!((up.n_in(), up.n_out()), (3, 4));
        assert_eq!(
            up.out_nbr()[3 * 8 + 5],
            2,
            "fine site 3 reads coarse site 2"
        );
        assert!(s.downsample(1).is_err());
    }
}
