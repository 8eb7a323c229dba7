// Dense Cholesky of the reduced system, over its free coordinates only: the
// fastest choice while they are a few hundred. Fixed and inactive coordinates
// are identity rows of the reduced system (SchurSolver::reduce), decoupled
// from the rest, so leaving them out changes no solution: the port's growth
// frees a few hundred of its 1 208 coordinates at a time, and a dense matrix
// sized by all of them cost 1 208^3 / 3 flops per factorisation.

#include <Eigen/Cholesky>

#include "block_system.h"

namespace lprcal::internal {

namespace {

class DenseReducedSolver final : public ReducedSystemSolver {
 public:
  DenseReducedSolver(int dimension, const std::vector<std::array<int, 2>>& pair_of_slot,
                     const std::vector<char>& free_coordinate)
      : pair_of_slot_(pair_of_slot), compact_index_(static_cast<std::size_t>(dimension), -1) {
    for (int c = 0; c < dimension; ++c) {
      if (free_coordinate[static_cast<std::size_t>(c)] != 0) {
        compact_index_[static_cast<std::size_t>(c)] = static_cast<int>(free_.size());
        free_.push_back(c);
      }
    }
    const auto size = static_cast<Eigen::Index>(free_.size());
    matrix_.resize(size, size);
  }

  bool factorize(const std::vector<Mat2>& blocks) override {
    matrix_.setZero();
    for (std::size_t s = 0; s < pair_of_slot_.size(); ++s) {
      const auto [i, j] = pair_of_slot_[s];
      for (int br = 0; br < 2; ++br) {
        const int row = compact_index_[static_cast<std::size_t>(2 * i + br)];
        if (row < 0) {
          continue;
        }
        for (int bc = 0; bc < 2; ++bc) {
          const int column = compact_index_[static_cast<std::size_t>(2 * j + bc)];
          if (column < 0) {
            continue;
          }
          // A diagonal block is read from its upper triangle, as CHOLMOD reads it.
          const double value = i == j && br > bc ? blocks[s](bc, br) : blocks[s](br, bc);
          matrix_(row, column) = value;
          matrix_(column, row) = value;
        }
      }
    }
    llt_.compute(matrix_);
    return llt_.info() == Eigen::Success;
  }

  void solve(const Eigen::MatrixXd& rhs, Eigen::MatrixXd* x) override {
    compact_rhs_.resize(static_cast<Eigen::Index>(free_.size()), rhs.cols());
    for (std::size_t r = 0; r < free_.size(); ++r) {
      compact_rhs_.row(static_cast<Eigen::Index>(r)) = rhs.row(free_[r]);
    }
    compact_solution_ = llt_.solve(compact_rhs_);
    // The identity rows solve to their right-hand side.
    *x = rhs;
    for (std::size_t r = 0; r < free_.size(); ++r) {
      x->row(free_[r]) = compact_solution_.row(static_cast<Eigen::Index>(r));
    }
  }

  const char* name() const override { return "dense"; }

 private:
  const std::vector<std::array<int, 2>>& pair_of_slot_;
  std::vector<int> compact_index_;  // the free coordinate's row, or -1
  std::vector<int> free_;           // the reduced system's row of each compact one
  Eigen::MatrixXd matrix_;
  Eigen::LLT<Eigen::MatrixXd> llt_;
  Eigen::MatrixXd compact_rhs_;
  Eigen::MatrixXd compact_solution_;
};

}  // namespace

std::unique_ptr<ReducedSystemSolver> make_dense_reduced_solver(
    int dimension, const std::vector<std::array<int, 2>>& pair_of_slot,
    const std::vector<char>& free_coordinate) {
  return std::make_unique<DenseReducedSolver>(dimension, pair_of_slot, free_coordinate);
}

}  // namespace lprcal::internal
