// Dense Cholesky of the reduced system: the fastest choice while 2p is a few hundred.

#include <Eigen/Cholesky>

#include "block_system.h"

namespace lprcal::internal {

namespace {

class DenseReducedSolver final : public ReducedSystemSolver {
 public:
  DenseReducedSolver(int dimension, const std::vector<std::array<int, 2>>& pair_of_slot)
      : matrix_(dimension, dimension), pair_of_slot_(pair_of_slot) {}

  bool factorize(const std::vector<Mat2>& blocks) override {
    matrix_.setZero();
    for (std::size_t s = 0; s < pair_of_slot_.size(); ++s) {
      const auto [i, j] = pair_of_slot_[s];
      matrix_.block<2, 2>(2 * i, 2 * j) = blocks[s];
      if (i != j) {
        matrix_.block<2, 2>(2 * j, 2 * i) = blocks[s].transpose();
      } else {
        matrix_(2 * i + 1, 2 * i) = blocks[s](0, 1);
      }
    }
    llt_.compute(matrix_);
    return llt_.info() == Eigen::Success;
  }

  void solve(const Eigen::MatrixXd& rhs, Eigen::MatrixXd* x) override { *x = llt_.solve(rhs); }

  const char* name() const override { return "dense"; }

 private:
  Eigen::MatrixXd matrix_;
  const std::vector<std::array<int, 2>>& pair_of_slot_;
  Eigen::LLT<Eigen::MatrixXd> llt_;
};

}  // namespace

std::unique_ptr<ReducedSystemSolver> make_dense_reduced_solver(
    int dimension, const std::vector<std::array<int, 2>>& pair_of_slot) {
  return std::make_unique<DenseReducedSolver>(dimension, pair_of_slot);
}

}  // namespace lprcal::internal
