#include "block_system.h"

#include <Eigen/Dense>
#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <thread>

namespace lprcal::internal {

void BlockSystem::reset(const Problem& problem) {
  tt.assign(problem.num_transponders(), Mat2::Zero());
  gt.assign(problem.num_transponders(), Vec2::Zero());
  // Sized, not cleared: clearing them was 7 % of the full port's solve (the
  // observation blocks alone are 39 MB there, cleared at every linearisation).
  bb.resize(problem.num_cycles());
  gb.resize(problem.num_cycles());
  tb.resize(problem.num_obs());
}

ActiveSet ActiveSet::from_state(const Problem& problem, const State& state,
                                const std::vector<char>& obs_allowed, bool fix_known) {
  ActiveSet active;
  active.transponder_free.assign(2 * problem.num_transponders(), 0);
  for (int t = 0; t < problem.num_transponders(); ++t) {
    if (state.transponder_active[t] == 0) {
      continue;
    }
    for (int c = 0; c < 2; ++c) {
      active.transponder_free[2 * t + c] = (fix_known && problem.held(t, c)) ? 0 : 1;
    }
  }
  active.position_active = state.position_active;
  active.obs_used.assign(problem.num_obs(), 0);
  for (int k = 0; k < problem.num_cycles(); ++k) {
    if (state.position_active[k] == 0) {
      continue;
    }
    for (int o = problem.cycle_begin[k]; o < problem.cycle_begin[k + 1]; ++o) {
      const bool allowed = obs_allowed.empty() || obs_allowed[o] != 0;
      active.obs_used[o] = (allowed && state.transponder_active[problem.obs[o].transponder] != 0);
    }
  }
  return active;
}

namespace {

// A B^T of two 2 x 2 blocks by hand, summed in the order Eigen sums it (so
// the results are the same to the bit): Eigen's expression went through a
// temporary on the stack, once for every pair of a cycle's ranges.
Mat2 times_transpose(const Mat2& a, const Mat2& b) {
  Mat2 out;
  out(0, 0) = a(0, 0) * b(0, 0) + a(0, 1) * b(0, 1);
  out(1, 0) = a(1, 0) * b(0, 0) + a(1, 1) * b(0, 1);
  out(0, 1) = a(0, 0) * b(1, 0) + a(0, 1) * b(1, 1);
  out(1, 1) = a(1, 0) * b(1, 0) + a(1, 1) * b(1, 1);
  return out;
}

// Damping scale per coordinate. The magnitude, because Newton's Hessian can
// have negative diagonal entries far from the minimum.
double clamp_diagonal(double value) {
  return std::clamp(std::abs(value), 1e-6, 1e32);
}

Mat2 damped(const Mat2& m, double lambda) {
  Mat2 out = m;
  out(0, 0) += lambda * clamp_diagonal(m(0, 0));
  out(1, 1) += lambda * clamp_diagonal(m(1, 1));
  return out;
}

}  // namespace

int thread_count(int requested) {
  const int count =
      requested > 0 ? requested : static_cast<int>(std::thread::hardware_concurrency());
  return std::clamp(count, 1, kMaxThreads);
}

int thread_count(int requested, int pieces) {
  return std::min(thread_count(requested), std::max(1, pieces));
}

int cycle_pass_threads(int requested, int cycles) {
  constexpr int kCyclesPerThread = 10000;
  return thread_count(requested, cycles / kCyclesPerThread);
}

WorkerPool::WorkerPool(int threads) {
  for (int w = 1; w < threads; ++w) {
    workers_.emplace_back([this, w] { loop(w); });
  }
}

WorkerPool::~WorkerPool() {
  {
    std::lock_guard<std::mutex> lock(mutex_);
    stop_ = true;
  }
  start_.notify_all();
  for (std::thread& worker : workers_) {
    worker.join();
  }
}

void WorkerPool::run(int count, const std::function<void(int, int, int)>& body) {
  const int chunks = size();
  if (chunks == 1) {
    body(0, 0, count);
    return;
  }
  {
    std::lock_guard<std::mutex> lock(mutex_);
    body_ = &body;
    count_ = count;
    pending_ = chunks - 1;
    ++generation_;
  }
  start_.notify_all();
  body(0, 0, chunk_begin(count, 1));
  std::unique_lock<std::mutex> lock(mutex_);
  done_.wait(lock, [this] { return pending_ == 0; });
  body_ = nullptr;
}

void WorkerPool::loop(int worker) {
  long long seen = 0;
  for (;;) {
    const std::function<void(int, int, int)>* body = nullptr;
    int count = 0;
    {
      std::unique_lock<std::mutex> lock(mutex_);
      start_.wait(lock, [&] { return stop_ || generation_ != seen; });
      if (stop_) {
        return;
      }
      seen = generation_;
      body = body_;
      count = count_;
    }
    (*body)(worker, chunk_begin(count, worker), chunk_begin(count, worker + 1));
    {
      std::lock_guard<std::mutex> lock(mutex_);
      --pending_;
    }
    done_.notify_one();
  }
}

void WorkerPool::set_chunks(std::vector<int> boundaries) {
  if (static_cast<int>(boundaries.size()) != size() + 1 || boundaries.front() != 0 ||
      !std::is_sorted(boundaries.begin(), boundaries.end())) {
    throw std::logic_error("WorkerPool::set_chunks: needs size() + 1 ascending boundaries from 0");
  }
  chunks_ = std::move(boundaries);
}

int WorkerPool::chunk_begin(int count, int chunk) const {
  if (!chunks_.empty() && count == chunks_.back()) {
    return chunks_[static_cast<std::size_t>(chunk)];
  }
  return static_cast<int>(static_cast<long long>(count) * chunk / size());
}

SchurSolver::SchurSolver(const Problem& problem, const ActiveSet& active, LinearSolverType type,
                         int dense_limit, int threads, int min_cycles_for_threads)
    : problem_(problem), active_(active), type_(type), dense_limit_(dense_limit) {
  threads_ = thread_count(threads);
  const auto active_cycles =
      std::count_if(active.position_active.begin(), active.position_active.end(),
                    [](char position) { return position != 0; });
  if (threads_ > 1 && active_cycles >= min_cycles_for_threads) {
    pool_ = std::make_unique<WorkerPool>(threads_);
  } else {
    threads_ = 1;
  }
  const int p = problem.num_transponders();
  pair_slot_.assign(static_cast<std::size_t>(p) * p, -1);
  // The slot of pair (i, j), i <= j, numbered in order of first appearance.
  auto slot_of = [&](int i, int j) {
    int& slot = pair_slot_[static_cast<std::size_t>(i) * p + j];
    if (slot < 0) {
      slot = static_cast<int>(pair_of_slot_.size());
      pair_of_slot_.push_back({i, j});
    }
    return slot;
  };
  // Every transponder has its diagonal block, so inactive ones become identity rows.
  for (int t = 0; t < p; ++t) {
    slot_of(t, t);
  }
  // One pass over the drive: each cycle's used ranges, and the slot and kind
  // of each pair of them (a pair's slot is made where it first appears).
  cycle_obs_begin_.assign(problem.num_cycles() + 1, 0);
  cycle_pair_begin_.assign(problem.num_cycles() + 1, 0);
  // Reserved for every range of the active cycles: grown by push_back, the
  // two lists (1.2 M and 4 M entries on the port) were copied as they grew,
  // 5 ms of the 35 ms a whole-drive solver took to set up.
  std::size_t most_obs = 0;
  std::size_t most_pairs = 0;
  for (int k = 0; k < problem.num_cycles(); ++k) {
    if (active.position_active[k] != 0) {
      const std::size_t count = problem.cycle_begin[k + 1] - problem.cycle_begin[k];
      most_obs += count;
      most_pairs += count * (count + 1) / 2;
    }
  }
  cycle_obs_.reserve(most_obs);
  cycle_pair_code_.reserve(most_pairs);
  for (int k = 0; k < problem.num_cycles(); ++k) {
    cycle_obs_begin_[k] = static_cast<int>(cycle_obs_.size());
    cycle_pair_begin_[k] = static_cast<int>(cycle_pair_code_.size());
    if (active.position_active[k] == 0) {
      continue;
    }
    const std::size_t first = cycle_obs_.size();
    for (int o = problem.cycle_begin[k]; o < problem.cycle_begin[k + 1]; ++o) {
      if (active.obs_used[o] != 0) {
        cycle_obs_.push_back(o);
      }
    }
    const int count = static_cast<int>(cycle_obs_.size() - first);
    max_cycle_obs_ = std::max(max_cycle_obs_, count);
    for (int a = 0; a < count; ++a) {
      const int ta = problem.obs[cycle_obs_[first + a]].transponder;
      for (int b = a; b < count; ++b) {
        const int tb = problem.obs[cycle_obs_[first + b]].transponder;
        const int kind = ta == tb ? (a != b ? 2 : 0) : (ta < tb ? 0 : 1);
        cycle_pair_code_.push_back(slot_of(std::min(ta, tb), std::max(ta, tb)) * 4 + kind);
      }
    }
  }
  num_pairs_ = static_cast<int>(pair_of_slot_.size());
  cycle_obs_begin_[problem.num_cycles()] = static_cast<int>(cycle_obs_.size());
  if (pool_ != nullptr) {
    // Equal shares of the used ranges, which is where the per-cycle loops work.
    std::vector<int> boundaries(static_cast<std::size_t>(threads_) + 1, 0);
    const long long used = cycle_obs_.size();
    for (int w = 1; w < threads_; ++w) {
      const auto share = static_cast<int>(used * w / threads_);
      boundaries[static_cast<std::size_t>(w)] = static_cast<int>(
          std::lower_bound(cycle_obs_begin_.begin(), cycle_obs_begin_.end(), share) -
          cycle_obs_begin_.begin());
    }
    boundaries.back() = problem.num_cycles();
    pool_->set_chunks(std::move(boundaries));
  }
  cycle_pair_begin_[problem.num_cycles()] = static_cast<int>(cycle_pair_code_.size());
  partial_blocks_.resize(threads_);
  partial_rhs_.resize(threads_);
  partial_wc_.assign(threads_, std::vector<Mat2>(max_cycle_obs_));
  worker_ok_.assign(threads_, 1);
  choose_reduced_solver();
}

void SchurSolver::choose_reduced_solver() {
  const int free_coordinates = static_cast<int>(
      std::count(active_.transponder_free.begin(), active_.transponder_free.end(), 1));
  bool use_dense = type_ == LinearSolverType::kDense;
  if (type_ == LinearSolverType::kAutomatic) {
    use_dense = free_coordinates <= dense_limit_;
  }
  const int dimension = 2 * problem_.num_transponders();
  if (use_dense) {
    // Factorises the free coordinates alone: made for the free set it is given.
    reduced_ = make_dense_reduced_solver(dimension, pair_of_slot_, active_.transponder_free);
  } else if (reduced_ == nullptr || reduced_uses_free_set_) {
    // Its pattern holds every pair's whole block, fixed coordinates as
    // identity rows, so its symbolic analysis does not depend on the free set.
    reduced_ = make_cholmod_reduced_solver(dimension, pair_of_slot_);
  }
  reduced_uses_free_set_ = use_dense;
}

void SchurSolver::free_coordinates_changed() {
  choose_reduced_solver();
}

SchurSolver::~SchurSolver() = default;

const char* SchurSolver::linear_solver_name() const {
  return reduced_->name();
}

bool SchurSolver::reduce(const BlockSystem& system, double lambda) {
  if (!reduce_unmasked(system, lambda)) {
    return false;
  }
  mask_held_coordinates();
  return true;
}

bool SchurSolver::reduce_unmasked(const BlockSystem& system, double lambda) {
  const int p = problem_.num_transponders();
  const int n = problem_.num_cycles();
  position_inverse_.resize(n);

  // Each worker accumulates into its own blocks; summed afterwards, so no locks.
  std::fill(worker_ok_.begin(), worker_ok_.end(), 1);
  split_over(pool_.get(), problem_.num_cycles(), [&](int w, int begin, int end) {
    std::vector<Mat2>& blocks = partial_blocks_[w];
    std::vector<Vec2>& rhs = partial_rhs_[w];
    blocks.assign(num_pairs_, Mat2::Zero());
    rhs.assign(p, Vec2::Zero());
    std::vector<Mat2>& wc = partial_wc_[w];  // W_o C_k^-1 of the cycle's used observations
    for (int k = begin; k < end; ++k) {
      if (active_.position_active[k] == 0) {
        continue;
      }
      Mat2 inverse;
      if (!invert_spd(damped(system.bb[k], lambda), &inverse)) {
        // A position whose ranges do not fix it (lines of sight parallel): the
        // system is regularised for this block (at least 1e-8 damping plus
        // 1e-9 I), which the gain ratio of the caller then judges like any step.
        if (!invert_spd(damped(system.bb[k], std::max(lambda, 1e-8)) + Mat2::Identity() * 1e-9,
                        &inverse)) {
          worker_ok_[w] = 0;
          return;
        }
      }
      position_inverse_[k] = inverse;
      const Vec2 cinv_gb = inverse * system.gb[k];
      const int* used = cycle_obs_.data() + cycle_obs_begin_[k];
      const int count = cycle_obs_begin_[k + 1] - cycle_obs_begin_[k];
      for (int a = 0; a < count; ++a) {
        // rhs_t = -g_t + W C^-1 g_b, S -= W C^-1 W^T
        const Mat2& w_o = system.tb[used[a]];
        rhs[problem_.obs[used[a]].transponder] += w_o * cinv_gb;
        wc[a] = w_o * inverse;
      }
      const int* code = cycle_pair_code_.data() + cycle_pair_begin_[k];
      for (int a = 0; a < count; ++a) {
        for (int b = a; b < count; ++b, ++code) {
          const Mat2 product = times_transpose(wc[a], system.tb[used[b]]);
          Mat2& block = blocks[*code >> 2];
          switch (*code & 3) {
            case 0:
              block -= product;
              break;
            case 1:
              block -= product.transpose();
              break;
            default:
              block -= product + product.transpose();
              break;
          }
        }
      }
    }
  });
  for (char ok : worker_ok_) {
    if (ok == 0) {
      return false;
    }
  }
  blocks_.swap(partial_blocks_[0]);
  rhs_.swap(partial_rhs_[0]);
  for (int w = 1; w < threads_; ++w) {
    for (int s = 0; s < num_pairs_; ++s) {
      blocks_[s] += partial_blocks_[w][s];
    }
    for (int t = 0; t < p; ++t) {
      rhs_[t] += partial_rhs_[w][t];
    }
  }
  for (int t = 0; t < p; ++t) {
    blocks_[pair_slot_[static_cast<std::size_t>(t) * p + t]] += damped(system.tt[t], lambda);
    rhs_[t] -= system.gt[t];
  }
  return true;
}

void SchurSolver::mask_held_coordinates() {
  // Fixed and inactive coordinates: identity row and column, zero right-hand side.
  for (int s = 0; s < num_pairs_; ++s) {
    const auto [i, j] = pair_of_slot_[s];
    for (int c = 0; c < 2; ++c) {
      if (active_.transponder_free[2 * i + c] == 0) {
        blocks_[s].row(c).setZero();
      }
      if (active_.transponder_free[2 * j + c] == 0) {
        blocks_[s].col(c).setZero();
      }
    }
    if (i == j) {
      for (int c = 0; c < 2; ++c) {
        if (active_.transponder_free[2 * i + c] == 0) {
          blocks_[s](c, c) = 1.0;
          rhs_[i](c) = 0.0;
        }
      }
    }
  }
}

bool SchurSolver::solve(const BlockSystem& system, double lambda, std::vector<Vec2>* dT,
                        std::vector<Vec2>* dB) {
  const int p = problem_.num_transponders();
  if (!reduce(system, lambda) || !reduced_->factorize(blocks_)) {
    return false;
  }
  rhs_matrix_.resize(2 * p, 1);
  for (int t = 0; t < p; ++t) {
    rhs_matrix_.block<2, 1>(2 * t, 0) = rhs_[t];
  }
  Eigen::MatrixXd& x = solution_;
  reduced_->solve(rhs_matrix_, &x);
  if (!x.allFinite()) {
    return false;
  }
  dT->assign(p, Vec2::Zero());
  for (int t = 0; t < p; ++t) {
    for (int c = 0; c < 2; ++c) {
      (*dT)[t](c) = active_.transponder_free[2 * t + c] != 0 ? x(2 * t + c, 0) : 0.0;
    }
  }
  back_substitute(system, *dT, dB);
  return true;
}

void SchurSolver::back_substitute(const BlockSystem& system, const std::vector<Vec2>& dT,
                                  std::vector<Vec2>* dB) {
  dB->assign(problem_.num_cycles(), Vec2::Zero());
  split_over(pool_.get(), problem_.num_cycles(), [&](int, int begin, int end) {
    for (int k = begin; k < end; ++k) {
      if (active_.position_active[k] == 0) {
        continue;
      }
      Vec2 r = -system.gb[k];
      for (int i = cycle_obs_begin_[k]; i < cycle_obs_begin_[k + 1]; ++i) {
        const int o = cycle_obs_[i];
        // r -= W^T dT by hand, in the order Eigen sums it: the expression
        // went through a temporary on the stack for every range, and the
        // whole Schur step took a sixth longer.
        const Mat2& w = system.tb[o];
        const Vec2& step = dT[problem_.obs[o].transponder];
        r.x() -= w(0, 0) * step.x() + w(1, 0) * step.y();
        r.y() -= w(0, 1) * step.x() + w(1, 1) * step.y();
      }
      (*dB)[k] = position_inverse_[k] * r;
    }
  });
}

bool SchurSolver::steps_freeing_each(const BlockSystem& system, double lambda,
                                     const std::vector<int>& coordinates,
                                     std::vector<std::vector<Vec2>>* dT,
                                     std::vector<std::vector<Vec2>>* dB) {
  const int p = problem_.num_transponders();
  const int m = static_cast<int>(coordinates.size());
  for (const int c : coordinates) {
    if (c < 0 || c >= 2 * p || active_.transponder_free[c] != 0) {
      return false;  // only a held coordinate has a row of its own to border with
    }
  }
  if (!reduce_unmasked(system, lambda)) {
    return false;
  }
  // Column c of the unmasked reduced matrix over the coordinates held free
  // (the bordered system's off-diagonal part), its diagonal entry and
  // right-hand side, before the masking clears them. Slot (i, j), i <= j,
  // holds block S_ij; S_ji is its transpose.
  Eigen::MatrixXd columns = Eigen::MatrixXd::Zero(2 * p, m);
  std::vector<double> diagonal(static_cast<std::size_t>(m), 0.0);
  std::vector<double> rhs_c(static_cast<std::size_t>(m), 0.0);
  for (int s = 0; s < num_pairs_; ++s) {
    const auto [i, j] = pair_of_slot_[s];
    for (int q = 0; q < m; ++q) {
      const int t = coordinates[q] / 2;
      const int axis = coordinates[q] % 2;
      if (j == t) {
        for (int a = 0; a < 2; ++a) {
          columns(2 * i + a, q) = blocks_[s](a, axis);
        }
      } else if (i == t) {
        for (int a = 0; a < 2; ++a) {
          columns(2 * j + a, q) = blocks_[s](axis, a);
        }
      }
    }
  }
  for (int q = 0; q < m; ++q) {
    diagonal[q] = columns(coordinates[q], q);
    rhs_c[q] = rhs_[coordinates[q] / 2](coordinates[q] % 2);
  }
  mask_held_coordinates();
  if (!reduced_->factorize(blocks_)) {
    return false;
  }
  for (int q = 0; q < m; ++q) {
    for (int r = 0; r < 2 * p; ++r) {
      if (active_.transponder_free[r] == 0) {
        columns(r, q) = 0.0;
      }
    }
  }
  // u = S_FF^-1 r_F, v_c = S_FF^-1 s_c in one solve.
  rhs_matrix_.resize(2 * p, m + 1);
  for (int t = 0; t < p; ++t) {
    rhs_matrix_.block<2, 1>(2 * t, 0) = rhs_[t];
  }
  rhs_matrix_.rightCols(m) = columns;
  reduced_->solve(rhs_matrix_, &solution_);
  if (!solution_.allFinite()) {
    return false;
  }
  dT->assign(static_cast<std::size_t>(m), std::vector<Vec2>(p, Vec2::Zero()));
  dB->assign(static_cast<std::size_t>(m), {});
  for (int q = 0; q < m; ++q) {
    // [S_FF s_c; s_c^T d_c] [x_F; x_c] = [r_F; r_c]
    const double complement = diagonal[q] - columns.col(q).dot(solution_.col(q + 1));
    if (!(complement > 0.0)) {
      return false;
    }
    const double step_c = (rhs_c[q] - columns.col(q).dot(solution_.col(0))) / complement;
    std::vector<Vec2>& step = (*dT)[q];
    for (int t = 0; t < p; ++t) {
      for (int c = 0; c < 2; ++c) {
        if (active_.transponder_free[2 * t + c] != 0) {
          step[t](c) = solution_(2 * t + c, 0) - solution_(2 * t + c, q + 1) * step_c;
        }
      }
    }
    step[coordinates[q] / 2](coordinates[q] % 2) = step_c;
    back_substitute(system, step, &(*dB)[q]);
  }
  return true;
}

void ReducedSystemSolver::inverse_diagonal_blocks(int dimension, std::vector<Mat2>* blocks) {
  const int p = dimension / 2;
  blocks->assign(p, Mat2::Zero());
  constexpr int kBatchTransponders = 128;
  for (int first = 0; first < p; first += kBatchTransponders) {
    const int last = std::min(p, first + kBatchTransponders);
    Eigen::MatrixXd rhs = Eigen::MatrixXd::Zero(dimension, 2 * (last - first));
    for (int t = first; t < last; ++t) {
      rhs(2 * t, 2 * (t - first)) = 1.0;
      rhs(2 * t + 1, 2 * (t - first) + 1) = 1.0;
    }
    Eigen::MatrixXd x;
    solve(rhs, &x);
    for (int t = first; t < last; ++t) {
      (*blocks)[t] = x.block<2, 2>(2 * t, 2 * (t - first));
    }
  }
}

bool SchurSolver::transponder_covariance(const BlockSystem& system, std::vector<Mat2>* covariance) {
  const int p = problem_.num_transponders();
  if (!reduce(system, 0.0) || !reduced_->factorize(blocks_)) {
    return false;
  }
  // The diagonal blocks of S^-1 are what we need.
  reduced_->inverse_diagonal_blocks(2 * p, covariance);
  for (int t = 0; t < p; ++t) {
    Mat2 block = (*covariance)[t];
    for (int c = 0; c < 2; ++c) {
      if (active_.transponder_free[2 * t + c] == 0) {
        block.row(c).setZero();
        block.col(c).setZero();
      }
    }
    (*covariance)[t] = 0.5 * (block + block.transpose());
  }
  for (const Mat2& c : *covariance) {
    if (!c.allFinite()) {
      return false;
    }
  }
  return true;
}

}  // namespace lprcal::internal
