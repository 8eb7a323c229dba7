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
    if (cholmod_solve2(CHOLMOD_A, factor_, &b, nullptr, &solution_, nullptr, &work_y_, &work_e_,
                       &common_) == 0 ||
        solution_ == nullptr) {
      x->setConstant(rhs.rows(), rhs.cols(), std::numeric_limits<double>::quiet_NaN());
      return;
    }
    *x = Eigen::Map<Eigen::MatrixXd>(static_cast<double*>(solution_->x), rhs.rows(), rhs.cols());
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
};

}  // namespace

std::unique_ptr<ReducedSystemSolver> make_cholmod_reduced_solver(
    int dimension, const std::vector<std::array<int, 2>>& pair_of_slot) {
  return std::make_unique<CholmodReducedSolver>(dimension, pair_of_slot);
}

}  // namespace lprcal::internal
