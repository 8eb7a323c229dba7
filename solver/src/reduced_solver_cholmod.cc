// Sparse Cholesky of the reduced system with CHOLMOD. Transponders far apart
// never share a cycle, so the reduced matrix of a large site is sparse and,
// after a fill-reducing ordering (AMD/METIS as CHOLMOD chooses), cheap to factor.
// The pattern is fixed for a SchurSolver's life: analyse once, factor per iteration.

#include <cholmod.h>

#include <algorithm>
#include <limits>
#include <stdexcept>

#include "block_system.h"

namespace lprcal::internal {

namespace {

class CholmodReducedSolver final : public ReducedSystemSolver {
 public:
  CholmodReducedSolver(int dimension, const std::vector<std::array<int, 2>>& pair_of_slot) {
    cholmod_start(&common_);
    common_.print = 0;
    common_.error_handler = nullptr;
    // Always LL': CHOLMOD's default for small systems is LDL', which succeeds on
    // an indefinite matrix, while the caller relies on a failed factorisation to
    // raise the damping (Newton's Hessian is indefinite far from the minimum).
    common_.final_ll = 1;
    common_.supernodal = CHOLMOD_AUTO;
    // Upper triangle in compressed columns. Column c holds, for every block
    // (i, j) with i <= j and 2j or 2j+1 == c, the rows of block row i.
    std::vector<std::vector<std::pair<int, int>>> columns(dimension);  // (row, value slot)
    for (std::size_t s = 0; s < pair_of_slot.size(); ++s) {
      const auto [i, j] = pair_of_slot[s];
      for (int bc = 0; bc < 2; ++bc) {
        for (int br = 0; br < 2; ++br) {
          if (i == j && br > bc) {
            continue;  // lower triangle of a diagonal block
          }
          columns[2 * j + bc].push_back({2 * i + br, static_cast<int>(s * 4 + br * 2 + bc)});
        }
      }
    }
    std::size_t nnz = 0;
    for (auto& column : columns) {
      std::sort(column.begin(), column.end());
      nnz += column.size();
    }
    matrix_ = cholmod_allocate_sparse(dimension, dimension, nnz, /*sorted=*/1, /*packed=*/1,
                                      /*stype=*/1, CHOLMOD_REAL, &common_);
    if (matrix_ == nullptr) {
      throw std::runtime_error("CHOLMOD: cannot allocate the reduced system");
    }
    auto* column_start = static_cast<int*>(matrix_->p);
    auto* row_index = static_cast<int*>(matrix_->i);
    entry_source_.resize(nnz);
    std::size_t entry = 0;
    for (int c = 0; c < dimension; ++c) {
      column_start[c] = static_cast<int>(entry);
      for (const auto& [row, source] : columns[c]) {
        row_index[entry] = row;
        entry_source_[entry] = source;
        ++entry;
      }
    }
    column_start[dimension] = static_cast<int>(entry);
    factor_ = cholmod_analyze(matrix_, &common_);
    if (factor_ == nullptr) {
      throw std::runtime_error("CHOLMOD: symbolic analysis of the reduced system failed");
    }
  }

  ~CholmodReducedSolver() override {
    cholmod_free_dense(&solution_, &common_);
    cholmod_free_dense(&work_y_, &common_);
    cholmod_free_dense(&work_e_, &common_);
    cholmod_free_factor(&factor_, &common_);
    cholmod_free_sparse(&matrix_, &common_);
    cholmod_finish(&common_);
  }

  bool factorize(const std::vector<Mat2>& blocks) override {
    auto* values = static_cast<double*>(matrix_->x);
    for (std::size_t e = 0; e < entry_source_.size(); ++e) {
      const int source = entry_source_[e];
      const Mat2& block = blocks[source / 4];
      values[e] = block((source % 4) / 2, source % 2);
    }
    cholmod_factorize(matrix_, factor_, &common_);
    return common_.status == CHOLMOD_OK && factor_->minor == factor_->n;
  }

  void solve(const Eigen::MatrixXd& rhs, Eigen::MatrixXd* x) override {
    if (!solve_system(CHOLMOD_A, rhs)) {
      x->setConstant(rhs.rows(), rhs.cols(), std::numeric_limits<double>::quiet_NaN());
      return;
    }
    *x = solution(rhs);
  }

  // With S = P^T L L^T P, e_a^T S^-1 e_b is the dot product of L^-1 P e_a
  // and L^-1 P e_b: the forward solves alone, half the work of solving S for
  // every unit vector (that was the port's covariance, 0.16 s on one core).
  void inverse_diagonal_blocks(int dimension, std::vector<Mat2>* blocks) override {
    if (factor_->is_ll == 0 || static_cast<int>(factor_->n) != dimension) {
      ReducedSystemSolver::inverse_diagonal_blocks(dimension, blocks);
      return;
    }
    const int p = dimension / 2;
    const auto* permutation = static_cast<const int*>(factor_->Perm);
    std::vector<int> permuted_row(static_cast<std::size_t>(dimension));
    for (int i = 0; i < dimension; ++i) {
      permuted_row[static_cast<std::size_t>(permutation[i])] = i;
    }
    blocks->assign(p, Mat2::Zero());
    constexpr int kBatchTransponders = 128;
    Eigen::MatrixXd rhs;
    for (int first = 0; first < p; first += kBatchTransponders) {
      const int last = std::min(p, first + kBatchTransponders);
      rhs.setZero(dimension, 2 * (last - first));
      for (int t = first; t < last; ++t) {
        for (int c = 0; c < 2; ++c) {
          rhs(permuted_row[static_cast<std::size_t>(2 * t + c)], 2 * (t - first) + c) = 1.0;
        }
      }
      if (!solve_system(CHOLMOD_L, rhs)) {
        blocks->assign(p, Mat2::Constant(std::numeric_limits<double>::quiet_NaN()));
        return;
      }
      const auto x = solution(rhs);
      for (int t = first; t < last; ++t) {
        const auto a = x.col(2 * (t - first));
        const auto b = x.col(2 * (t - first) + 1);
        Mat2& block = (*blocks)[t];
        block(0, 0) = a.dot(a);
        block(1, 1) = b.dot(b);
        block(0, 1) = block(1, 0) = a.dot(b);
      }
    }
  }

  const char* name() const override { return "cholmod"; }

 private:
  cholmod_common common_{};
  cholmod_sparse* matrix_ = nullptr;
  cholmod_factor* factor_ = nullptr;
  cholmod_dense* solution_ = nullptr;  // reused by cholmod_solve2
  cholmod_dense* work_y_ = nullptr;
  cholmod_dense* work_e_ = nullptr;
  std::vector<int> entry_source_;  // per stored entry: 4 * slot + 2 * row + col in the block

  // One of CHOLMOD's systems (CHOLMOD_A: S x = b; CHOLMOD_L: L x = b) for
  // `rhs` into solution_; false where CHOLMOD failed.
  bool solve_system(int system, const Eigen::MatrixXd& rhs) {
    cholmod_dense b;
    b.nrow = rhs.rows();
    b.ncol = rhs.cols();
    b.nzmax = rhs.size();
    b.d = rhs.rows();
    b.x = const_cast<double*>(rhs.data());
    b.z = nullptr;
    b.xtype = CHOLMOD_REAL;
    b.dtype = CHOLMOD_DOUBLE;
    // cholmod_solve2 keeps its solution and workspaces between calls: an LM
    // iteration allocates nothing here once they have the right shape.
    return cholmod_solve2(system, factor_, &b, nullptr, &solution_, nullptr, &work_y_, &work_e_,
                          &common_) != 0 &&
           solution_ != nullptr;
  }
  Eigen::Map<const Eigen::MatrixXd> solution(const Eigen::MatrixXd& rhs) const {
    return {static_cast<const double*>(solution_->x), rhs.rows(), rhs.cols()};
  }
};

}  // namespace

std::unique_ptr<ReducedSystemSolver> make_cholmod_reduced_solver(
    int dimension, const std::vector<std::array<int, 2>>& pair_of_slot) {
  return std::make_unique<CholmodReducedSolver>(dimension, pair_of_slot);
}

}  // namespace lprcal::internal
