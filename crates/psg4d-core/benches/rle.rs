//! RLE-domain IoU against decode-then-compare IoU on 640×480 object masks,
//! measured in one run. `cargo bench -p psg4d-core --bench rle`
//!
//! Masks are unions of 1–3 ellipses (typical object silhouettes) with a few
//! holes, pairs overlapping as predictions and ground truth do.

use psg4d_core::Rle;
use std::hint::black_box;
use std::time::Instant;

const H: u32 = 480;
const W: u32 = 640;

struct Lcg(u64);
impl Lcg {
    fn next(&mut self) -> f64 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (self.0 >> 11) as f64 / (1u64 << 53) as f64
    }
}

fn object_mask(rng: &mut Lcg, cx: f64, cy: f64) -> Vec<u8> {
    let mut bits = vec![0u8; (H * W) as usize];
    let parts = 1 + (rng.next() * 3.0) as usize;
    for p in 0..parts {
        let (ex, ey) = (
            cx + (rng.next() - 0.5) * 60.0,
            cy + (rng.next() - 0.5) * 60.0,
        );
        let (rx, ry) = (20.0 + rng.next() * 80.0, 20.0 + rng.next() * 80.0);
        let hole = p == 1;
        for y in 0..H as usize {
            for x in 0..W as usize {
                let d = ((x as f64 - ex) / rx).powi(2) + ((y as f64 - ey) / ry).powi(2);
                if d <= 1.0 {
                    bits[y * W as usize + x] = if hole && d < 0.05 { 0 } else { 1 };
                }
            }
        }
    }
    bits
}

fn decoded_iou(a: &Rle, b: &Rle) -> f64 {
    let (da, db) = (a.decode_column_major(), b.decode_column_major());
    let (mut i, mut u) = (0u64, 0u64);
    for (x, y) in da.iter().zip(&db) {
        i += (x & y) as u64;
        u += (x | y) as u64;
    }
    if u == 0 {
        0.0
    } else {
        i as f64 / u as f64
    }
}

fn time<F: FnMut() -> f64>(reps: usize, mut f: F) -> (f64, f64) {
    let mut best = f64::INFINITY;
    let mut sum = 0.0;
    for _ in 0..reps {
        let t = Instant::now();
        sum += black_box(f());
        best = best.min(t.elapsed().as_secs_f64());
    }
    (best, sum)
}

fn main() {
    let mut rng = Lcg(7);
    let pairs: Vec<(Rle, Rle)> = (0..64)
        .map(|_| {
            let (cx, cy) = (100.0 + rng.next() * 440.0, 100.0 + rng.next() * 280.0);
            let a = object_mask(&mut rng, cx, cy);
            let (dx, dy) = ((rng.next() - 0.5) * 40.0, (rng.next() - 0.5) * 40.0);
            let b = object_mask(&mut rng, cx + dx, cy + dy);
            (
                Rle::encode_row_major(H, W, &a).unwrap(),
                Rle::encode_row_major(H, W, &b).unwrap(),
            )
        })
        .collect();
    let runs: usize = pairs
        .iter()
        .map(|(a, b)| a.counts().len() + b.counts().len())
        .sum();
    let mean_area: f64 =
        pairs.iter().map(|(a, _)| a.area() as f64).sum::<f64>() / pairs.len() as f64;
    let check: f64 = pairs
        .iter()
        .map(|(a, b)| (a.iou(b).unwrap() - decoded_iou(a, b)).abs())
        .fold(0.0, f64::max);
    assert!(check < 1e-12, "the two IoUs disagree by {check}");

    let (t_rle, s1) = time(20, || pairs.iter().map(|(a, b)| a.iou(b).unwrap()).sum());
    let (t_dec, s2) = time(5, || pairs.iter().map(|(a, b)| decoded_iou(a, b)).sum());
    assert!((s1 / 20.0 - s2 / 5.0).abs() < 1e-9);
    let n = pairs.len() as f64;
    println!(
        "RLE IoU benchmark: {} mask pairs of {W}x{H}, mean area {:.0} px, mean {:.0} runs per mask",
        pairs.len(),
        mean_area,
        runs as f64 / (2.0 * n)
    );
    println!("  rle-domain iou      {:>10.2} us/pair", t_rle / n * 1e6);
    println!("  decode-then-compare {:>10.2} us/pair", t_dec / n * 1e6);
    println!("  speed-up            {:>10.1}x", t_dec / t_rle);
}
