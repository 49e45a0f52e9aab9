//! The GEMM dispatch every dense and sparse kernel shares: row-major or
//! transposed views of slices, `gemm`'s kernels on the CPU's widest
//! vector unit, and the thread count.

use crate::scalar::Float;

/// A row-major or transposed view of a matrix for [`matmul`].
#[derive(Clone, Copy)]
pub struct Mat<T> {
    ptr: *const T,
    rs: isize,
    cs: isize,
}

impl<T> Mat<T> {
    pub fn rows(s: &[T], cols: usize) -> Self {
        Mat {
            ptr: s.as_ptr(),
            rs: cols as isize,
            cs: 1,
        }
    }
    /// The transpose of the row-major `s` with `cols` columns.
    pub fn transposed(s: &[T], cols: usize) -> Self {
        Mat {
            ptr: s.as_ptr(),
            rs: 1,
            cs: cols as isize,
        }
    }
    /// The matrix at `s` whose element `(i, j)` is `s[i·rs + j·cs]` (the
    /// caller's `m`, `n` or `k` must keep it inside `s`).
    pub fn strided(s: &[T], rs: usize, cs: usize) -> Self {
        Mat {
            ptr: s.as_ptr(),
            rs: rs as isize,
            cs: cs as isize,
        }
    }
    /// The columns `from..` of the row-major `s` whose rows are `stride`
    /// long.
    pub fn columns_from(s: &[T], stride: usize, from: usize) -> Self {
        Mat {
            ptr: s[from..].as_ptr(),
            rs: stride as isize,
            cs: 1,
        }
    }
}

impl<T> Mat<T> {
    /// This matrix transposed.
    pub fn t(self) -> Self {
        Mat {
            ptr: self.ptr,
            rs: self.cs,
            cs: self.rs,
        }
    }
}

/// A pointer that tiles writing disjoint parts of one output share.
#[derive(Clone, Copy)]
pub struct Shared<T>(pub *mut T);
// SAFETY: only used to write disjoint elements from different threads.
unsafe impl<T> Send for Shared<T> {}
unsafe impl<T> Sync for Shared<T> {}

impl<T> Shared<T> {
    /// The element `i` places on. (A method, so that closures capture the
    /// whole `Shared`, not its raw pointer.)
    ///
    /// # Safety
    /// `i` must be inside the allocation.
    pub unsafe fn at(self, i: usize) -> *mut T {
        unsafe { self.0.add(i) }
    }
}

/// `dst (m×n, row-major) = [dst +] lhs (m×k) · rhs (k×n)`.
pub fn matmul<T: Float>(
    dst: &mut [T],
    (m, n, k): (usize, usize, usize),
    lhs: Mat<T>,
    rhs: Mat<T>,
    accumulate: bool,
    threads: usize,
) {
    assert!(dst.len() >= m * n);
    // SAFETY: `dst` holds m×n elements with rows n apart.
    unsafe {
        matmul_to(
            dst.as_mut_ptr(),
            n,
            (m, n, k),
            lhs,
            rhs,
            accumulate,
            threads,
        )
    }
}

/// [`matmul`] into `m` rows of `n` elements, `rs` apart, from `dst`.
///
/// # Safety
/// `dst` must be valid for writes of those elements, and no other thread
/// may touch them meanwhile.
pub unsafe fn matmul_to<T: Float>(
    dst: *mut T,
    rs: usize,
    (m, n, k): (usize, usize, usize),
    lhs: Mat<T>,
    rhs: Mat<T>,
    accumulate: bool,
    threads: usize,
) {
    let par = if threads > 1 {
        gemm::Parallelism::Rayon(threads)
    } else {
        gemm::Parallelism::None
    };
    // SAFETY: the caller vouches for `dst`; `lhs` and `rhs` point into
    // slices that the callers size as m×k and k×n under the given strides.
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            dst,
            1,
            rs as isize,
            accumulate,
            lhs.ptr,
            lhs.cs,
            lhs.rs,
            rhs.ptr,
            rhs.cs,
            rhs.rs,
            T::ONE,
            T::ONE,
            false,
            false,
            false,
            par,
        )
    }
}

pub fn threads() -> usize {
    rayon::current_num_threads().max(1)
}
