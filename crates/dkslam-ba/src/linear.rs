//! Block-sparse symmetric systems and their faer sparse Cholesky.
//!
//! The pattern (which `b x b` blocks are non-zero, lower triangle) is fixed for a problem's
//! structure: the CSC pattern and the symbolic factorisation (AMD ordering, elimination tree,
//! supernodes) are built once in [`BlockSystem::new`], and every LM iteration only scatters
//! new block values and refactorises numerically into buffers owned here (no allocation).

use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::cholesky::llt::factor::LltRegularization;
use faer::sparse::linalg::cholesky::{
    factorize_symbolic_cholesky, CholeskySymbolicParams, LltRef, SymbolicCholesky,
    SymbolicCholeskyRaw, SymmetricOrdering,
};
use faer::sparse::linalg::SupernodalThreshold;
use faer::sparse::{SparseColMatRef, SymbolicSparseColMatRef};
use faer::{Conj, MatMut, Par, Side, Spec};

use crate::error::{BaError, Result};
use crate::options::LinearSolver;

/// A symmetric block-sparse matrix of `n_blocks x n_blocks` blocks of size `b`, its lower
/// triangle stored in CSC, with a cached symbolic Cholesky.
pub(crate) struct BlockSystem {
    b: usize,
    dim: usize,
    /// For each block column `j`, the block rows `i >= j` present, ascending (the first is `j`).
    column_blocks: Vec<Vec<usize>>,
    /// For each block column `j`, the slot (index into the caller's block list) of each entry
    /// of `column_blocks[j]`.
    column_slots: Vec<Vec<usize>>,
    col_ptr: Vec<usize>,
    row_idx: Vec<usize>,
    values: Vec<f64>,
    symbolic: SymbolicCholesky<usize>,
    l_values: Vec<f64>,
    factor_scratch: MemBuffer,
    solve_scratch: MemBuffer,
    supernodal: bool,
}

/// The factorisation and solves run on one thread: on problem-49-7776 (441 unknowns) faer's
/// parallel supernodal factorisation was slower than the sequential one (measured in
/// docs/benchmarks.md, section "Bundle adjustment (`cargo xtask bench ba`)").
const PAR: Par = Par::Seq;

impl std::fmt::Debug for BlockSystem {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("BlockSystem")
            .field("block", &self.b)
            .field("dim", &self.dim)
            .field("nnz", &self.row_idx.len())
            .field("supernodal", &self.supernodal)
            .finish()
    }
}

impl BlockSystem {
    /// `blocks[k] = (i, j)` with `i >= j`: block row and column of slot `k`. Every diagonal
    /// block `(j, j)` must be present. Slots are the order in which [`Self::assemble`] takes
    /// the block values.
    pub(crate) fn new(
        n_blocks: usize,
        b: usize,
        blocks: &[(usize, usize)],
        solver: LinearSolver,
    ) -> Result<Self> {
        let mut column: Vec<Vec<(usize, usize)>> = vec![Vec::new(); n_blocks];
        for (slot, &(i, j)) in blocks.iter().enumerate() {
            if i < j || i >= n_blocks {
                return Err(BaError::Linear(format!(
                    "block ({i}, {j}) is not in the lower triangle of {n_blocks} blocks"
                )));
            }
            column[j].push((i, slot));
        }
        let mut column_blocks = Vec::with_capacity(n_blocks);
        let mut column_slots = Vec::with_capacity(n_blocks);
        for (j, mut c) in column.into_iter().enumerate() {
            c.sort_unstable();
            if c.first().map(|&(i, _)| i) != Some(j) {
                return Err(BaError::Linear(format!("diagonal block {j} is missing")));
            }
            if c.windows(2).any(|w| w[0].0 == w[1].0) {
                return Err(BaError::Linear(format!(
                    "a block in column {j} is repeated"
                )));
            }
            column_blocks.push(c.iter().map(|&(i, _)| i).collect::<Vec<_>>());
            column_slots.push(c.iter().map(|&(_, s)| s).collect::<Vec<_>>());
        }
        let dim = n_blocks * b;
        let mut col_ptr = Vec::with_capacity(dim + 1);
        let mut row_idx = Vec::new();
        col_ptr.push(0);
        for (j, rows) in column_blocks.iter().enumerate() {
            for a in 0..b {
                for &i in rows {
                    let start = if i == j { a } else { 0 };
                    for r in start..b {
                        row_idx.push(i * b + r);
                    }
                }
                col_ptr.push(row_idx.len());
            }
            let _ = j;
        }
        let sym = SymbolicSparseColMatRef::new_checked(dim, dim, &col_ptr, None, &row_idx);
        let threshold = match solver {
            LinearSolver::Auto => SupernodalThreshold::AUTO,
            LinearSolver::Simplicial => SupernodalThreshold::FORCE_SIMPLICIAL,
            LinearSolver::Supernodal => SupernodalThreshold::FORCE_SUPERNODAL,
        };
        let params = CholeskySymbolicParams {
            supernodal_flop_ratio_threshold: threshold,
            ..Default::default()
        };
        let symbolic =
            factorize_symbolic_cholesky(sym, Side::Lower, SymmetricOrdering::Amd, params)
                .map_err(|e| BaError::Linear(format!("symbolic factorisation: {e:?}")))?;
        let supernodal = matches!(symbolic.raw(), SymbolicCholeskyRaw::Supernodal(_));
        let l_values = vec![0.0; symbolic.len_val()];
        let factor_scratch =
            MemBuffer::try_new(symbolic.factorize_numeric_llt_scratch::<f64>(PAR, Spec::default()))
                .map_err(|e| BaError::Linear(format!("scratch allocation: {e:?}")))?;
        let solve_scratch = MemBuffer::try_new(symbolic.solve_in_place_scratch::<f64>(1, PAR))
            .map_err(|e| BaError::Linear(format!("scratch allocation: {e:?}")))?;
        let nnz = row_idx.len();
        Ok(Self {
            b,
            dim,
            column_blocks,
            column_slots,
            col_ptr,
            row_idx,
            values: vec![0.0; nnz],
            symbolic,
            l_values,
            factor_scratch,
            solve_scratch,
            supernodal,
        })
    }

    /// The matrix dimension.
    #[cfg(test)]
    pub(crate) fn dim(&self) -> usize {
        self.dim
    }

    /// Whether the factorisation is supernodal.
    pub(crate) fn is_supernodal(&self) -> bool {
        self.supernodal
    }

    /// Scatters block values (slot order of [`Self::new`], each block `b x b` column-major;
    /// for diagonal blocks only the lower triangle is read).
    pub(crate) fn assemble(&mut self, block_values: &[f64]) {
        let b = self.b;
        let bb = b * b;
        let mut k = 0;
        for (j, rows) in self.column_blocks.iter().enumerate() {
            let slots = &self.column_slots[j];
            for a in 0..b {
                for (&i, &slot) in rows.iter().zip(slots) {
                    let block = &block_values[slot * bb..(slot + 1) * bb];
                    let start = if i == j { a } else { 0 };
                    for r in start..b {
                        // column-major: element (r, a) at a * b + r
                        self.values[k] = block[a * b + r];
                        k += 1;
                    }
                }
            }
        }
    }

    /// Factorises the assembled matrix and solves `A x = rhs` in place. `false` when the matrix
    /// is not numerically positive definite (the caller increases the damping).
    pub(crate) fn factorize_and_solve(&mut self, rhs: &mut [f64]) -> bool {
        let sym = SymbolicSparseColMatRef::new_checked(
            self.dim,
            self.dim,
            &self.col_ptr,
            None,
            &self.row_idx,
        );
        let a = SparseColMatRef::new(sym, &self.values);
        let factored = self.symbolic.factorize_numeric_llt::<f64>(
            &mut self.l_values,
            a,
            Side::Lower,
            LltRegularization::default(),
            PAR,
            MemStack::new(&mut self.factor_scratch),
            Spec::default(),
        );
        if factored.is_err() {
            return false;
        }
        let llt = LltRef::<'_, usize, f64>::new(&self.symbolic, &self.l_values);
        let rhs_mat = MatMut::from_column_major_slice_mut(rhs, self.dim, 1);
        llt.solve_in_place_with_conj(
            Conj::No,
            rhs_mat,
            PAR,
            MemStack::new(&mut self.solve_scratch),
        );
        rhs.iter().all(|v| v.is_finite())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn solves_a_block_tridiagonal_system() {
        // 3 blocks of 2: A = tridiagonal with diagonal 4, off-diagonal -1 (SPD).
        let n = 6;
        let mut dense = nalgebra::DMatrix::<f64>::zeros(n, n);
        for i in 0..n {
            dense[(i, i)] = 4.0 + i as f64 * 0.1;
            if i + 1 < n {
                dense[(i + 1, i)] = -1.0;
                dense[(i, i + 1)] = -1.0;
            }
        }
        let blocks = [(0, 0), (1, 0), (1, 1), (2, 1), (2, 2)];
        let mut sys = BlockSystem::new(3, 2, &blocks, LinearSolver::Auto).expect("pattern");
        let mut vals = Vec::new();
        for &(i, j) in &blocks {
            for a in 0..2 {
                for r in 0..2 {
                    vals.push(dense[(i * 2 + r, j * 2 + a)]);
                }
            }
        }
        for solver in [LinearSolver::Simplicial, LinearSolver::Supernodal] {
            let mut s = BlockSystem::new(3, 2, &blocks, solver).expect("pattern");
            s.assemble(&vals);
            let x_true = nalgebra::DVector::from_fn(n, |i, _| i as f64 - 2.5);
            let b = &dense * &x_true;
            let mut x: Vec<f64> = b.iter().copied().collect();
            assert!(s.factorize_and_solve(&mut x));
            for i in 0..n {
                assert!((x[i] - x_true[i]).abs() < 1e-12, "{solver:?}: {x:?}");
            }
        }
        sys.assemble(&vals);
        assert_eq!(sys.dim(), 6);
    }

    #[test]
    fn an_indefinite_matrix_is_reported_not_solved() {
        let blocks = [(0, 0)];
        let mut s = BlockSystem::new(1, 2, &blocks, LinearSolver::Auto).expect("pattern");
        s.assemble(&[1.0, 2.0, 2.0, 1.0]);
        let mut x = vec![1.0, 1.0];
        assert!(!s.factorize_and_solve(&mut x));
    }

    #[test]
    fn a_missing_diagonal_block_is_an_error() {
        assert!(BlockSystem::new(2, 3, &[(0, 0), (1, 0)], LinearSolver::Auto).is_err());
        assert!(BlockSystem::new(2, 3, &[(0, 1), (0, 0), (1, 1)], LinearSolver::Auto).is_err());
    }
}
