#pragma once
// Linearised systems with the survey's structure: unknowns are 2-vectors
// (transponders and antenna positions); every observation couples exactly one
// transponder with one position. Both objectives fill a BlockSystem; the
// SchurSolver eliminates the positions (2x2 blocks, one per cycle) and solves
// the reduced 2p x 2p system for the transponders, dense or with CHOLMOD.

#include <condition_variable>
#include <functional>
#include <memory>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include "lprcal/solve.h"
#include "problem.h"

namespace lprcal::internal {

struct BlockSystem {
  std::vector<Mat2> tt;  // per transponder: d2/dT dT
  std::vector<Vec2> gt;  // per transponder: gradient
  std::vector<Mat2> bb;  // per cycle: d2/dB dB
  std::vector<Vec2> gb;  // per cycle: gradient
  std::vector<Mat2> tb;  // per observation: d2/dT_i dB_k

  // Clears the transponder blocks and sizes the others. The blocks of an
  // active cycle and of a used observation are written by the linearisation
  // (cleared at the start of each active cycle); no one reads the others.
  void reset(const Problem& problem);
};

// Which unknowns take part in a solve and which observations are used.
struct ActiveSet {
  std::vector<char> transponder_free;  // per coordinate (2 per transponder): estimated
  std::vector<char> position_active;   // per cycle
  std::vector<char> obs_used;          // per observation

  // Observations count only between an active transponder and an active position.
  static ActiveSet from_state(const Problem& problem, const State& state,
                              const std::vector<char>& obs_allowed, bool fix_known);
  bool transponder_active(int t) const {
    return transponder_free[2 * t] != 0 || transponder_free[2 * t + 1] != 0;
  }
};

class ReducedSystemSolver;

// SolveOptions::threads' upper bound: no pool has more workers.
constexpr int kMaxThreads = 64;

// The threads to run on for a requested count: 0 is every core; at least 1,
// at most kMaxThreads.
int thread_count(int requested);
// The threads for `pieces` independent pieces of work: thread_count(requested),
// no more than the pieces, at least 1.
int thread_count(int requested, int pieces);
// The threads for one light pass over a drive's cycles (a residual, a count,
// a test per cycle): one per 10 000 cycles, so a drive of fewer than 20 000
// stays on one thread (such a pass is a few milliseconds there). The solve's
// residual test, underdetermined cycles and relocated cycles share it.
int cycle_pass_threads(int requested, int cycles);

// Threads kept for the life of a SchurSolver: the per-cycle loops of every LM
// iteration are split over them without starting a thread each time (a fresh
// std::thread per reduction made two cores slower than one).
class WorkerPool {
 public:
  explicit WorkerPool(int threads);
  ~WorkerPool();
  WorkerPool(const WorkerPool&) = delete;
  WorkerPool& operator=(const WorkerPool&) = delete;

  int size() const { return static_cast<int>(workers_.size()) + 1; }
  // Runs body(worker, begin, end) over [0, count) in size() chunks; the calling
  // thread takes chunk 0. Returns when all chunks are done.
  void run(int count, const std::function<void(int, int, int)>& body);
  // Where run() over boundaries.back() items splits them: size() + 1
  // boundaries from 0. A window of the drive has its work in a few of the
  // cycles, and even shares of the cycle numbers left it on one thread. Any
  // other count is split evenly.
  void set_chunks(std::vector<int> boundaries);

 private:
  void loop(int worker);
  int chunk_begin(int count, int chunk) const;

  std::vector<std::thread> workers_;
  std::mutex mutex_;
  std::condition_variable start_;
  std::condition_variable done_;
  const std::function<void(int, int, int)>* body_ = nullptr;
  int count_ = 0;
  std::vector<int> chunks_;  // set_chunks(), or empty
  long long generation_ = 0;
  int pending_ = 0;
  bool stop_ = false;
};

// Runs body(worker, begin, end) over [0, count): on the pool's threads where
// there is one, else at once on this thread as worker 0.
template <typename Body>
void split_over(WorkerPool* pool, int count, const Body& body) {
  if (pool == nullptr) {
    body(0, 0, count);
    return;
  }
  pool->run(count, body);
}

// Below this many active cycles a second thread does not pay for its
// hand-over. Counted over the active cycles, not the drive's: the start
// values' growth refines windows of a few cycles of the port's 200 000. At
// 20 000 the loop (5 500 cycles) and every refinement of the port's thinned
// start ran on one core; at 2 000, with the cycles split by their used ranges
// (WorkerPool::set_chunks), the loop's solve took 0.90x the time.
constexpr int kMinCyclesForThreads = 2000;

class SchurSolver {
 public:
  SchurSolver(const Problem& problem, const ActiveSet& active, LinearSolverType type,
              int dense_limit, int threads, int min_cycles_for_threads = kMinCyclesForThreads);
  ~SchurSolver();
  SchurSolver(const SchurSolver&) = delete;
  SchurSolver& operator=(const SchurSolver&) = delete;

  // Solves (H + lambda * D) [dT; dB] = -[gT; gB], D = diag(H) clamped to
  // [1e-6, 1e32]. Inactive and fixed unknowns get a zero step. Returns false
  // when the reduced system is not positive definite.
  bool solve(const BlockSystem& system, double lambda, std::vector<Vec2>* dT,
             std::vector<Vec2>* dB);

  // The transponder blocks of H^-1 (undamped; zero for fixed or inactive
  // coordinates): the covariance of the transponders with the positions
  // marginalised, in the units of H. Returns false if H is singular.
  bool transponder_covariance(const BlockSystem& system, std::vector<Mat2>* covariance);

  // The step solve() takes with one held coordinate of this solver's
  // ActiveSet freed, for each of `coordinates` (2 t + axis) in turn, from one
  // factorisation of the system as it is: each is the bordered system's
  // solution, the freed coordinate's row and column taken from the reduced
  // blocks that holding it masks. (*dT)[i] is the transponder step with
  // coordinates[i] freed, (*dB)[i] the positions'. The known-coordinate
  // check's first looks, one per known coordinate, were each a
  // factorisation of the whole drive's reduced system. Each coordinate is
  // one the ActiveSet holds, of a located transponder. Returns false for a
  // coordinate it does not hold, where solve() would (not positive
  // definite), or where a freed coordinate's Schur complement is not
  // positive.
  bool steps_freeing_each(const BlockSystem& system, double lambda,
                          const std::vector<int>& coordinates, std::vector<std::vector<Vec2>>* dT,
                          std::vector<std::vector<Vec2>>* dB);

  const char* linear_solver_name() const;

  // The ActiveSet this solver was made on has changed its transponder_free
  // (its positions and observations as they were): the reduced system's
  // solver is chosen again, and made again where it depends on the free set.
  // The known-coordinate check frees one known coordinate at a time over the
  // same drive: a third of each first look was the solver's construction.
  void free_coordinates_changed();

  // The threads the per-cycle loops are split over; nullptr where the drive is
  // too short to pay for them. For the objective's linearisation and cost.
  WorkerPool* workers() const { return pool_.get(); }

 private:
  // The reduced system with every transponder coordinate in it, fixed and
  // inactive ones included; mask_held_coordinates() then makes those
  // identity rows and columns. reduce() is both.
  bool reduce_unmasked(const BlockSystem& system, double lambda);
  void mask_held_coordinates();
  bool reduce(const BlockSystem& system, double lambda);
  // Position steps from a transponder step, by the last reduction's blocks.
  void back_substitute(const BlockSystem& system, const std::vector<Vec2>& dT,
                       std::vector<Vec2>* dB);
  void choose_reduced_solver();

  const Problem& problem_;
  const ActiveSet& active_;
  LinearSolverType type_;
  int dense_limit_;
  bool reduced_uses_free_set_ = false;
  int threads_;
  std::unique_ptr<WorkerPool> pool_;  // only for drives long enough to pay for it
  int num_pairs_ = 0;
  // Per cycle, its used observations and, for each pair a <= b of them, the
  // reduced block it adds to: slot * 4 + kind (0 as is, 1 transposed, 2 the
  // same transponder twice), precomputed once per solver instead of looked up
  // in the p x p slot table every iteration.
  std::vector<int> cycle_obs_begin_;
  std::vector<int> cycle_obs_;
  std::vector<int> cycle_pair_begin_;
  std::vector<int> cycle_pair_code_;
  int max_cycle_obs_ = 0;
  // Kept between iterations so that an LM iteration allocates nothing.
  std::vector<std::vector<Mat2>> partial_blocks_;
  std::vector<std::vector<Vec2>> partial_rhs_;
  std::vector<std::vector<Mat2>> partial_wc_;
  std::vector<char> worker_ok_;
  Eigen::MatrixXd rhs_matrix_;
  Eigen::MatrixXd solution_;
  std::vector<int> pair_slot_;  // p*p, slot of (i, j) i <= j, -1 if never co-visible
  std::vector<std::array<int, 2>> pair_of_slot_;
  std::vector<Mat2> blocks_;            // reduced matrix blocks by slot
  std::vector<Vec2> rhs_;               // reduced right-hand side
  std::vector<Mat2> position_inverse_;  // per cycle (C_k + lambda D)^-1
  std::unique_ptr<ReducedSystemSolver> reduced_;
};

// Solves the reduced system: blocks by slot, upper triangle, and a right-hand side.
class ReducedSystemSolver {
 public:
  virtual ~ReducedSystemSolver() = default;
  virtual bool factorize(const std::vector<Mat2>& blocks) = 0;
  // Columns of `rhs` are solved independently.
  virtual void solve(const Eigen::MatrixXd& rhs, Eigen::MatrixXd* x) = 0;
  // The 2 x 2 diagonal blocks of the inverse of the matrix last factorised,
  // one per transponder (dimension / 2). By default from solves for unit
  // vectors in batches.
  virtual void inverse_diagonal_blocks(int dimension, std::vector<Mat2>* blocks);
  virtual const char* name() const = 0;
};

// Over the coordinates where `free_coordinate` is set (2 per transponder);
// the others are the reduced system's identity rows.
std::unique_ptr<ReducedSystemSolver> make_dense_reduced_solver(
    int dimension, const std::vector<std::array<int, 2>>& pair_of_slot,
    const std::vector<char>& free_coordinate);
std::unique_ptr<ReducedSystemSolver> make_cholmod_reduced_solver(
    int dimension, const std::vector<std::array<int, 2>>& pair_of_slot);

}  // namespace lprcal::internal
