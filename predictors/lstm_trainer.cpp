#include "predictors/lstm_trainer.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>
#include <utility>

#include <fmt/format.h>
#include <oneapi/tbb/blocked_range.h>
#include <oneapi/tbb/enumerable_thread_specific.h>
#include <oneapi/tbb/parallel_for.h>
#include <oneapi/tbb/partitioner.h>
#include <oneapi/tbb/task_arena.h>

#include "common/machine.h"
#include "common/random.h"
#include "common/stopwatch.h"
#include "common/tsan_annotations.h"
#include "predictors/lstm_sequence_graph.h"

namespace endocp {

namespace {

template <class T>
void Shuffle(std::vector<T>& v, SplitMix64& rng) {
  for (size_t i = v.size(); i > 1; --i) std::swap(v[i - 1], v[rng.Below(i)]);
}

// One agent of one episode, the unit of a mini-batch, and its number of windows.
struct AgentEpisode {
  int64_t episode;
  int agent;
  int windows;
};

struct EpisodeSplit {
  std::vector<int64_t> train, validation;  // episode indices, ascending
};

// The episode loaded last, kept so that consecutive items of one episode load it once.
class EpisodeCache {
 public:
  explicit EpisodeCache(TrajectorySource& source) : source_(source) {}
  // Loads episode e unless it is already there.
  const Trajectory& Get(int64_t e) {
    if (loaded_ != e) {
      source_.Load(e, trajectory_);
      loaded_ = e;
    }
    return trajectory_;
  }

 private:
  TrajectorySource& source_;
  Trajectory trajectory_;
  int64_t loaded_ = -1;
};

// Adam's moment estimates and step count.
struct AdamState {
  Eigen::VectorXd m, v;  // (num_params) first and second moments
  int64_t step = 0;
};

// Seeded split by episode, so the two agents of one episode never sit on both sides.
EpisodeSplit SplitEpisodes(int64_t episodes, double validation_fraction, uint64_t seed) {
  std::vector<int64_t> order(episodes);
  for (int64_t e = 0; e < episodes; ++e) order[e] = e;
  SplitMix64 split_rng(seed ^ 0x5EED5EED5EED5EEDULL);
  Shuffle(order, split_rng);
  int64_t n_val = static_cast<int64_t>(std::llround(validation_fraction * episodes));
  if (validation_fraction > 0 && episodes >= 2) n_val = std::clamp<int64_t>(n_val, 1, episodes - 1);
  if (episodes < 2) n_val = 0;
  EpisodeSplit split;
  split.validation.assign(order.begin(), order.begin() + n_val);
  split.train.assign(order.begin() + n_val, order.end());
  std::sort(split.validation.begin(), split.validation.end());
  std::sort(split.train.begin(), split.train.end());
  return split;
}

// Normalisation from every row of every agent of the `train` episodes (Welford, in
// episode order): the raw features, and the change of the increment d_{t+1} − d_t.
LstmNormalization FitNormalization(EpisodeCache& episodes, const std::vector<int64_t>& train,
                                   const LstmConfig& config) {
  const int f = config.num_features();
  Eigen::VectorXd mean_x = Eigen::VectorXd::Zero(f), m2_x = Eigen::VectorXd::Zero(f);
  Eigen::Vector2d mean_y = Eigen::Vector2d::Zero(), m2_y = Eigen::Vector2d::Zero();
  int64_t count_x = 0, count_y = 0;
  std::vector<double> x(f);
  int slots[kLstmMaxNeighbours];
  AgentSequence seq;
  for (int64_t e : train) {
    const Trajectory& tr = episodes.Get(e);
    for (int a = 0; a < tr.num_agents; ++a) {
      MakeAgentSequence(tr, a, config.dt, seq);
      for (int t = 0; t < seq.rows; ++t) {
        const FramePoint& p = seq.self[t];
        BuildLstmFeatures(p.px, p.py, p.dx, p.dy, seq.others.data() + static_cast<size_t>(t) * seq.num_others,
                          seq.num_others, config.neighbours, x.data(), slots);
        ++count_x;
        for (int i = 0; i < f; ++i) {
          const double delta = x[i] - mean_x[i];
          mean_x[i] += delta / count_x;
          m2_x[i] += delta * (x[i] - mean_x[i]);
        }
        if (t + 1 < seq.rows) {
          const Eigen::Vector2d y(seq.self[t + 1].dx - p.dx, seq.self[t + 1].dy - p.dy);
          ++count_y;
          const Eigen::Vector2d delta = y - mean_y;
          mean_y += delta / static_cast<double>(count_y);
          m2_y += (delta.array() * (y - mean_y).array()).matrix();
        }
      }
    }
  }
  // A feature that never varies (e.g. the neighbour flag with two agents) keeps std 1.
  LstmNormalization nz;
  nz.input_mean.resize(f);
  nz.input_std.resize(f);
  nz.output_mean.resize(kLstmOutputs);
  nz.output_std.resize(kLstmOutputs);
  for (int i = 0; i < f; ++i) {
    const double sd = count_x > 1 ? std::sqrt(m2_x[i] / (count_x - 1)) : 0.0;
    nz.input_mean[i] = mean_x[i];
    nz.input_std[i] = sd > 1e-9 ? sd : 1.0;
  }
  for (int i = 0; i < kLstmOutputs; ++i) {
    const double sd = count_y > 1 ? std::sqrt(m2_y[i] / (count_y - 1)) : 0.0;
    nz.output_mean[i] = mean_y[i];
    nz.output_std[i] = sd > 1e-12 ? sd : 1.0;
  }
  return nz;
}

// Every agent of the episodes that has a window (prediction times every `stride` steps),
// in episode then agent order.
std::vector<AgentEpisode> ListAgentEpisodes(const TrajectorySource& source,
                                            const std::vector<int64_t>& episodes, int horizon,
                                            int stride) {
  std::vector<AgentEpisode> items;
  for (int64_t e : episodes) {
    for (int a = 0; a < source.num_agents(e); ++a) {
      const int w = NumWindows(source.num_rows(e), horizon, stride);
      if (w > 0) items.push_back({e, a, w});
    }
  }
  return items;
}

// θ for a model of `shape`: U(−1/√H, 1/√H) for the LSTM weights, forget-gate bias 1, a
// small output layer so the untrained model starts near "increment + mean change".
Eigen::VectorXd InitialParameters(const LstmModel& shape, uint64_t seed) {
  SplitMix64 init_rng(seed);
  const LstmModel& m = shape;
  const int n = m.hidden();
  const double a = 1.0 / std::sqrt(static_cast<double>(n));
  Eigen::VectorXd params = Eigen::VectorXd::Zero(m.num_params());
  double* p = params.data();
  for (int l = 0; l < m.num_layers(); ++l) {
    for (int64_t i = m.w_offset(l); i < m.b_offset(l); ++i) p[i] = a * (2.0 * init_rng.Uniform() - 1.0);
    for (int i = 0; i < 4 * n; ++i) p[m.b_offset(l) + i] = (i >= n && i < 2 * n) ? 1.0 : 0.0;
  }
  for (int64_t i = m.out_w_offset(); i < m.out_b_offset(); ++i)
    p[i] = 0.1 * a * (2.0 * init_rng.Uniform() - 1.0);
  p[m.out_b_offset()] = p[m.out_b_offset() + 1] = 0.0;
  return params;
}

// Global-norm clipping of `grad`, then one Adam step of `params` with step size lr. A
// non-finite gradient is skipped, never applied.
void ClipAndAdamStep(const LstmTrainSettings& s, double lr, Eigen::VectorXd& grad,
                     AdamState& adam, Eigen::VectorXd& params) {
  const double norm = grad.norm();
  if (!std::isfinite(norm)) return;
  if (s.clip_norm > 0 && norm > s.clip_norm) grad *= s.clip_norm / norm;
  ++adam.step;
  adam.m = s.beta1 * adam.m + (1.0 - s.beta1) * grad;
  adam.v = s.beta2 * adam.v + (1.0 - s.beta2) * grad.cwiseAbs2();
  const double c1 = 1.0 - std::pow(s.beta1, static_cast<double>(adam.step));
  const double c2 = 1.0 - std::pow(s.beta2, static_cast<double>(adam.step));
  params.array() -= lr * (adam.m.array() / c1) / ((adam.v.array() / c2).sqrt() + s.adam_epsilon);
}

}  // namespace

// ---------------------------------------------------------------------------------------
// Trainer

void LstmTrainSettings::Validate() const {
  model.ValidateArchitecture();  // dt is replaced by the data's Δ
  RequireIn(horizon, kHorizonBounds, "LstmTrainSettings.horizon");
  RequireIn(history, kHistoryBounds, "LstmTrainSettings.history");
  RequireIn(window_stride, kWindowStrideBounds, "LstmTrainSettings.window_stride");
  RequireIn(epochs, kEpochsBounds, "LstmTrainSettings.epochs");
  RequireIn(batch_size, kBatchSizeBounds, "LstmTrainSettings.batch_size");
  RequireIn(learning_rate, kLearningRateBounds, "LstmTrainSettings.learning_rate");
  RequireIn(learning_rate_decay, kLearningRateDecayBounds, "LstmTrainSettings.learning_rate_decay");
  RequireIn(beta1, Bounds::ClosedOpen(0, 1), "LstmTrainSettings.beta1");
  RequireIn(beta2, Bounds::ClosedOpen(0, 1), "LstmTrainSettings.beta2");
  RequireIn(adam_epsilon, Bounds::Above(0), "LstmTrainSettings.adam_epsilon");
  RequireIn(clip_norm, kClipNormBounds, "LstmTrainSettings.clip_norm");
  RequireIn(validation_fraction, kValidationFractionBounds, "LstmTrainSettings.validation_fraction");
  RequireIn(patience, kPatienceBounds, "LstmTrainSettings.patience");
  RequireIn(threads, kThreadsBounds, "LstmTrainSettings.threads");
  RequireThreadCount(threads, "LstmTrainSettings.threads");
  RequireIn(gradient_chunks, kGradientChunksBounds, "LstmTrainSettings.gradient_chunks");
}

struct LstmTrainer::Impl {
  Impl(TrajectorySource& source, const LstmTrainSettings& st, Collective* processes)
      : s(st), arena(st.threads > 0 ? st.threads : tbb::task_arena::automatic), episodes(source),
        ranks(processes != nullptr ? *processes : serial) {}

  // Sizes Adam's moments (zero) and the batch-gradient buffers for num_params values. A
  // batch never holds more than the larger split's items, whatever batch_size says, so the
  // buffers are bounded by the data (--batch 100000000 on 40 episodes sizes 40 sequences);
  // every batch and chunk boundary is the same as with the full size.
  void InitOptimizer(int64_t num_params) {
    const int64_t items = std::max<int64_t>(
        1, static_cast<int64_t>(std::max(train_items.size(), validation_items.size())));
    const int batch = static_cast<int>(std::min<int64_t>(s.batch_size, items));
    adam.m = Eigen::VectorXd::Zero(num_params);
    adam.v = Eigen::VectorXd::Zero(num_params);
    adam.step = 0;
    grad = Eigen::VectorXd::Zero(num_params);
    const int chunks = std::min(s.gradient_chunks, batch);
    // Each chunk's column starts on a 64-byte boundary, as a vector of its own would: the
    // vectorised kernels that accumulate into it take another path for an unaligned head,
    // which would change the rounding.
    const Eigen::Index rows = (num_params + 15) / 16 * 16;
    if (s.single_precision) {
      chunk_grad_f = Eigen::MatrixXf::Zero(rows, chunks);
    } else {
      chunk_grad = Eigen::MatrixXd::Zero(rows, chunks);
    }
    chunk_loss.assign(chunks, 0.0);
    sequences.resize(batch);
  }

  // The sequences of items b0 + [lo, hi) into sequences[lo, hi) (the part of the block
  // [b0, b0 + count) this process computes); returns the windows of the whole block.
  int64_t LoadSequences(const std::vector<AgentEpisode>& items, int64_t b0, int count, int lo,
                        int hi, double dt) {
    int64_t windows = 0;
    for (int i = 0; i < count; ++i) {
      const AgentEpisode& it = items[b0 + i];
      if (i >= lo && i < hi) MakeAgentSequence(episodes.Get(it.episode), it.agent, dt, sequences[i]);
      windows += it.windows;
    }
    return windows;
  }

  // The chunks of a batch of `count` items (min(C, count)), the block of them this process
  // computes, and the items that block holds.
  int Chunks(int count) const { return std::min(s.gradient_chunks, count); }
  Block MyChunks(int count) const { return BlockOf(Chunks(count), ranks.rank(), ranks.size()); }
  Block ItemsOfChunks(int count, Block chunks) const {
    const int c = Chunks(count);
    return {chunks.first * count / c, chunks.last * count / c};
  }

  // Every process's part of `values` (rows = one item each, `row_bytes` each), in place:
  // process r computed the rows of BlockOf(n, r, R) for n = the row count it is given.
  void ShareRows(void* values, int64_t rows, int64_t row_bytes,
                 const std::function<Block(int)>& block_of) {
    if (!ranks.distributed()) return;
    std::vector<int64_t> offsets(ranks.size() + 1);
    for (int r = 0; r < ranks.size(); ++r) offsets[r] = block_of(r).first * row_bytes;
    offsets[ranks.size()] = rows * row_bytes;
    ranks.AllGather(values, offsets);
  }

  // Runs body(graph, i) for every i in [0, n) in the arena, with the running thread's graph.
  template <class Graph, class Body>
  void ParallelFor(tbb::enumerable_thread_specific<Graph>& graphs, int n, const Body& body) {
    [[maybe_unused]] int loop_start = 0, loop_done = 0;
    ENDOCP_HAND_OFF(&loop_start);
    arena.execute([&] {
      tbb::parallel_for(
          tbb::blocked_range<int>(0, n, 1),
          TbbBody([&](const tbb::blocked_range<int>& r) {
            ENDOCP_RECEIVE(&loop_start);
            Graph& graph = graphs.local();
            for (int i = r.begin(); i < r.end(); ++i) body(graph, i);
            ENDOCP_HAND_OFF(&loop_done);
          }),
          tbb::simple_partitioner());
    });
    ENDOCP_RECEIVE(&loop_done);
  }

  // scale · ∂(loss)/∂θ of sequences[0, count) into `out`, and returns their loss. A fixed
  // partition of the batch by position: chunk c holds items [c·count/C, (c+1)·count/C), is
  // computed into its own buffer, and the buffers are summed in chunk order (in double).
  double BatchGradient(const LstmModel& m, int count, double scale, Eigen::VectorXd& out) {
    if (s.single_precision) {
      params_f = m.params().cast<float>();
      return BatchGradient(graphs_f, params_f.data(), m, count, scale, chunk_grad_f, out);
    }
    return BatchGradient(graphs, m.params().data(), m, count, scale, chunk_grad, out);
  }
  // Over several processes, each computes its block of the chunks (MyChunks), the chunk
  // gradients and losses are gathered, and every process adds all of them in chunk order:
  // the same sum, bit for bit, as one process.
  template <class T>
  double BatchGradient(tbb::enumerable_thread_specific<LstmSequenceGraphT<T>>& g, const T* params,
                       const LstmModel& m, int count, double scale,
                       Eigen::Matrix<T, Eigen::Dynamic, Eigen::Dynamic>& chunk, Eigen::VectorXd& out) {
    const int chunks = Chunks(count);
    const Block mine = MyChunks(count);
    ParallelFor(g, static_cast<int>(mine.last - mine.first), [&](LstmSequenceGraphT<T>& graph, int i) {
      const int c = static_cast<int>(mine.first) + i;
      chunk.col(c).setZero();
      double l = 0.0;
      const int begin = c * count / chunks, end = (c + 1) * count / chunks;
      for (int k = begin; k < end; ++k)
        l += graph.Run(m, params, sequences[k], s.horizon, s.history, s.window_stride, scale,
                       chunk.col(c).data());
      chunk_loss[c] = l;
    });
    const auto block_of = [&](int r) { return BlockOf(chunks, r, ranks.size()); };
    ShareRows(chunk.data(), chunks, chunk.rows() * static_cast<int64_t>(sizeof(T)), block_of);
    ShareRows(chunk_loss.data(), chunks, sizeof(double), block_of);
    out.setZero();
    double batch_loss = 0.0;
    for (int c = 0; c < chunks; ++c) {
      out += chunk.col(c).head(out.size()).template cast<double>();
      batch_loss += chunk_loss[c];
    }
    return batch_loss;
  }

  // The loss of each of sequences[0, count) (all windows, stride 1), computed in parallel,
  // each process its block `mine` of them (then gathered); returns item_loss, of which
  // [0, count) hold them.
  const std::vector<double>& SequenceLosses(const LstmModel& m, int count, Block mine) {
    item_loss.resize(sequences.size());
    const int first = static_cast<int>(mine.first), n = static_cast<int>(mine.last - mine.first);
    if (s.single_precision) {
      params_f = m.params().cast<float>();
      ParallelFor(graphs_f, n, [&](LstmSequenceGraphF& graph, int i) {
        item_loss[first + i] =
            graph.Run(m, params_f.data(), sequences[first + i], s.horizon, 0, 1, 1.0, nullptr);
      });
    } else {
      ParallelFor(graphs, n, [&](LstmSequenceGraph& graph, int i) {
        item_loss[first + i] = graph.Run(m, sequences[first + i], s.horizon, 0, 1, 1.0, nullptr);
      });
    }
    ShareRows(item_loss.data(), count, sizeof(double),
              [&](int r) { return BlockOf(count, r, ranks.size()); });
    return item_loss;
  }

  // Whether any process was asked to stop (collective: every process calls it alike).
  bool Cancelled(const std::atomic<bool>* cancel) {
    return ranks.AnyOf(cancel != nullptr && cancel->load());
  }

  LstmTrainSettings s;
  tbb::task_arena arena;
  EpisodeCache episodes;
  tbb::enumerable_thread_specific<LstmSequenceGraph> graphs;     // double arithmetic
  tbb::enumerable_thread_specific<LstmSequenceGraphF> graphs_f;  // single precision
  Eigen::VectorXf params_f;                  // (num_params) θ rounded to float, per batch
  std::vector<AgentEpisode> train_items, validation_items;
  std::vector<AgentSequence> sequences;      // one mini-batch
  Eigen::MatrixXd chunk_grad;    // (num_params padded to 16, chunks): column c = chunk c, double arithmetic
  Eigen::MatrixXf chunk_grad_f;  // the same, single precision
  std::vector<double> chunk_loss;           // [chunk]
  std::vector<double> item_loss;            // [sequence]
  Eigen::VectorXd grad;                     // (num_params) the batch gradient
  AdamState adam;
  SerialCollective serial;  // the processes when none are given
  Collective& ranks;        // the processes that share each batch
};

LstmTrainer::LstmTrainer(TrajectorySource& source, const LstmTrainSettings& settings,
                         Collective* processes)
    : impl_((settings.Validate(), std::make_unique<Impl>(source, settings, processes))) {
  Impl& im = *impl_;
  const int64_t episodes = source.size();
  if (episodes < 1) throw std::invalid_argument("LSTM training: no episodes");
  EpisodeSplit split = SplitEpisodes(episodes, settings.validation_fraction, settings.seed);
  train_ = std::move(split.train);
  validation_ = std::move(split.validation);

  LstmConfig config = settings.model;
  config.dt = source.dt();
  model_ = std::make_shared<LstmModel>(config);
  LstmNormalization normalization = FitNormalization(im.episodes, train_, config);
  const int H = settings.horizon;
  im.train_items = ListAgentEpisodes(source, train_, H, settings.window_stride);
  im.validation_items = ListAgentEpisodes(source, validation_, H, 1);
  if (im.train_items.empty())
    throw std::invalid_argument(fmt::format(
        "LSTM training: no training window (every episode is shorter than H + 1 = {} rows)", H + 1));
  for (const AgentEpisode& it : im.train_items) train_windows_ += it.windows;
  model_->normalization = std::move(normalization);
  model_->params() = InitialParameters(*model_, settings.seed);
  im.InitOptimizer(model_->num_params());
}

LstmTrainer::~LstmTrainer() = default;

double LstmTrainer::TrainEpoch(const std::function<void(int64_t, int64_t)>& progress,
                               const std::atomic<bool>* cancel) {
  Impl& im = *impl_;
  const LstmTrainSettings& s = im.s;
  LstmModel& m = *model_;
  ++epoch_;
  std::vector<AgentEpisode> items = im.train_items;
  SplitMix64 rng(s.seed + 0x9E3779B97F4A7C15ULL * static_cast<uint64_t>(epoch_));
  Shuffle(items, rng);

  const int64_t total = static_cast<int64_t>(items.size());
  const double lr = s.learning_rate * std::pow(s.learning_rate_decay, epoch_ - 1);
  double loss_sum = 0.0;
  int64_t windows_sum = 0;
  for (int64_t b0 = 0; b0 < total; b0 += s.batch_size) {
    if (im.Cancelled(cancel)) break;
    const int count = static_cast<int>(std::min<int64_t>(s.batch_size, total - b0));
    const Block mine = im.ItemsOfChunks(count, im.MyChunks(count));
    const int64_t windows = im.LoadSequences(items, b0, count, static_cast<int>(mine.first),
                                             static_cast<int>(mine.last), m.config().dt);
    loss_sum += im.BatchGradient(m, count, 1.0 / static_cast<double>(windows), im.grad);
    windows_sum += windows;
    ClipAndAdamStep(s, lr, im.grad, im.adam, m.params());
    if (progress) progress(b0 + count, total);
  }
  return windows_sum > 0 ? loss_sum / windows_sum : 0.0;
}

bool LstmTrainer::Cancelled(const std::atomic<bool>* cancel) { return impl_->Cancelled(cancel); }

LstmTrainer::OptimizerState LstmTrainer::SaveState() const {
  return {epoch_, model_->params(), impl_->adam.m, impl_->adam.v, impl_->adam.step};
}

void LstmTrainer::RestoreState(const OptimizerState& st) {
  const Eigen::Index n = model_->params().size();
  if (st.params.size() != n || st.adam_m.size() != n || st.adam_v.size() != n || st.epoch < 0 ||
      st.adam_step < 0) {
    throw std::invalid_argument(
        "LSTM training checkpoint: it holds " + std::to_string(st.params.size()) +
        " parameters, this model has " + std::to_string(n) + " (other settings or data?)");
  }
  epoch_ = st.epoch;
  model_->params() = st.params;
  impl_->adam.m = st.adam_m;
  impl_->adam.v = st.adam_v;
  impl_->adam.step = st.adam_step;
}

double LstmTrainer::ValidationLoss() {
  Impl& im = *impl_;
  const LstmModel& m = *model_;
  const int64_t total = static_cast<int64_t>(im.validation_items.size());
  if (total == 0) return std::numeric_limits<double>::quiet_NaN();
  double loss = 0.0;
  int64_t windows = 0;
  const int block = static_cast<int>(im.sequences.size());
  for (int64_t b0 = 0; b0 < total; b0 += block) {
    const int count = static_cast<int>(std::min<int64_t>(block, total - b0));
    const Block mine = BlockOf(count, im.ranks.rank(), im.ranks.size());
    windows += im.LoadSequences(im.validation_items, b0, count, static_cast<int>(mine.first),
                                static_cast<int>(mine.last), m.config().dt);
    const std::vector<double>& item_loss = im.SequenceLosses(m, count, mine);
    for (int i = 0; i < count; ++i) loss += item_loss[i];
  }
  return windows > 0 ? loss / windows : std::numeric_limits<double>::quiet_NaN();
}

LstmTrainResult TrainLstm(TrajectorySource& source, const LstmTrainSettings& settings,
                          const LstmTrainHooks& hooks) {
  const auto& [on_epoch, on_batch, cancel, resume_from, on_checkpoint, processes] = hooks;
  const Stopwatch total;
  LstmTrainer trainer(source, settings, processes);
  LstmTrainResult result;
  result.validation_episodes = trainer.validation_episodes();
  LstmTrainCheckpoint state;
  state.best = trainer.model().params();
  state.best_loss = std::numeric_limits<double>::infinity();
  if (resume_from != nullptr) {
    if (resume_from->best.size() != state.best.size())
      throw std::invalid_argument("LSTM training checkpoint: best weights have the wrong size");
    state = *resume_from;
    trainer.RestoreState(state.optimizer);
  }
  bool stop = state.since_best >= settings.patience && !state.epochs.empty();
  result.stopped_early = stop;
  for (int epoch = trainer.epochs_done() + 1; !stop && epoch <= settings.epochs; ++epoch) {
    const Stopwatch epoch_clock;
    LstmEpochReport r;
    r.epoch = epoch;
    r.train_loss = trainer.TrainEpoch(on_batch, cancel);
    if (trainer.Cancelled(cancel)) {
      result.cancelled = true;
      break;
    }
    r.validation_loss = trainer.ValidationLoss();
    // Without a validation split, early stopping watches the training loss.
    const double watched = std::isnan(r.validation_loss) ? r.train_loss : r.validation_loss;
    r.seconds = epoch_clock.Seconds();
    r.windows_per_second = r.seconds > 0 ? trainer.train_windows() / r.seconds : 0.0;
    r.improved = watched < state.best_loss;
    if (r.improved) {
      state.best_loss = watched;
      state.best = trainer.model().params();
      state.best_epoch = epoch;
      state.since_best = 0;
    } else {
      ++state.since_best;
    }
    state.epochs.push_back(r);
    if (on_epoch) on_epoch(r);
    stop = state.since_best >= settings.patience;
    result.stopped_early = stop;
    if (on_checkpoint) {
      state.optimizer = trainer.SaveState();
      on_checkpoint(state);
    }
  }
  result.epochs = state.epochs;
  result.best_epoch = state.best_epoch;
  result.model = std::make_shared<LstmModel>(trainer.model());
  result.model->params() = state.best;
  result.best_validation_loss = state.best_loss;
  result.seconds = total.Seconds();
  return result;
}

}  // namespace endocp
