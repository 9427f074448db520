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

}  // namespace

// ---------------------------------------------------------------------------------------
// Trainer

void LstmTrainSettings::Validate() const {
  LstmConfig c = model;
  c.dt = 0.1;  // replaced by the data's Δ
  c.Validate();
  auto require = [](bool ok, const std::string& msg) {
    if (!ok) throw std::invalid_argument(msg);
  };
  require(horizon >= 1 && horizon <= kMaxPredictionHorizon,
          fmt::format("horizon must be in [1, {}], got {}", kMaxPredictionHorizon, horizon));
  require(history >= 0, "history must be >= 0 (0 = whole episode)");
  require(window_stride >= 1, "window stride must be >= 1");
  require(epochs >= 0, "epochs must be >= 0");
  require(batch_size >= 1, "batch size must be >= 1");
  require(std::isfinite(learning_rate) && learning_rate > 0, "learning rate must be > 0");
  require(learning_rate_decay > 0 && learning_rate_decay <= 1,
          "learning rate decay must be in (0, 1]");
  require(beta1 >= 0 && beta1 < 1 && beta2 >= 0 && beta2 < 1, "Adam betas must be in [0, 1)");
  require(std::isfinite(adam_epsilon) && adam_epsilon > 0, "Adam epsilon must be > 0");
  require(std::isfinite(clip_norm) && clip_norm >= 0, "clip norm must be >= 0");
  require(validation_fraction >= 0 && validation_fraction < 1,
          "validation fraction must be in [0, 1)");
  require(patience >= 1, "patience must be >= 1");
  require(threads >= 0, "threads must be >= 0");
  require(gradient_chunks >= 1, "gradient chunks must be >= 1");
}

struct LstmTrainer::Impl {
  struct Item {
    int64_t episode;
    int agent;
    int windows;
  };

  Impl(TrajectorySource& src, const LstmTrainSettings& st)
      : source(src),
        s(st),
        arena(st.threads > 0 ? st.threads : tbb::task_arena::automatic) {}

  // Loads episode e into `trajectory` unless it is already there.
  const Trajectory& Episode(int64_t e) {
    if (loaded != e) {
      source.Load(e, trajectory);
      loaded = e;
    }
    return trajectory;
  }

  TrajectorySource& source;
  LstmTrainSettings s;
  tbb::task_arena arena;
  tbb::enumerable_thread_specific<LstmSequenceGraph> graphs;
  std::vector<Item> train_items, validation_items;
  std::vector<AgentSequence> sequences;      // one mini-batch
  std::vector<Eigen::VectorXd> chunk_grad;  // [chunk] (num_params)
  std::vector<double> chunk_loss;
  std::vector<double> item_loss;
  Eigen::VectorXd grad, adam_m, adam_v;
  int64_t adam_step = 0;
  Trajectory trajectory;
  int64_t loaded = -1;
};

LstmTrainer::LstmTrainer(TrajectorySource& source, const LstmTrainSettings& settings)
    : impl_((settings.Validate(), std::make_unique<Impl>(source, settings))) {
  Impl& im = *impl_;
  const int64_t episodes = source.size();
  if (episodes < 1) throw std::invalid_argument("LSTM training: no episodes");

  // Split by episode, so the two agents of one episode never sit on both sides.
  std::vector<int64_t> order(episodes);
  for (int64_t e = 0; e < episodes; ++e) order[e] = e;
  SplitMix64 split_rng(settings.seed ^ 0x5EED5EED5EED5EEDULL);
  Shuffle(order, split_rng);
  int64_t n_val = static_cast<int64_t>(std::llround(settings.validation_fraction * episodes));
  if (settings.validation_fraction > 0 && episodes >= 2) n_val = std::clamp<int64_t>(n_val, 1, episodes - 1);
  if (episodes < 2) n_val = 0;
  validation_.assign(order.begin(), order.begin() + n_val);
  train_.assign(order.begin() + n_val, order.end());
  std::sort(validation_.begin(), validation_.end());
  std::sort(train_.begin(), train_.end());

  LstmConfig config = settings.model;
  config.dt = source.dt();
  model_ = std::make_shared<LstmModel>(config);
  const int f = config.num_features(), H = settings.horizon;

  // Normalisation from the training split (Welford, in episode order) and the items.
  Eigen::VectorXd mean_x = Eigen::VectorXd::Zero(f), m2_x = Eigen::VectorXd::Zero(f);
  Eigen::Vector2d mean_y = Eigen::Vector2d::Zero(), m2_y = Eigen::Vector2d::Zero();
  int64_t count_x = 0, count_y = 0;
  std::vector<double> x(f);
  int slots[kLstmMaxNeighbours];
  AgentSequence seq;
  for (int64_t e : train_) {
    const Trajectory& tr = im.Episode(e);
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
      const int w = NumWindows(seq.rows, H, settings.window_stride);
      if (w > 0) {
        im.train_items.push_back({e, a, w});
        train_windows_ += w;
      }
    }
  }
  for (int64_t e : validation_) {
    for (int a = 0; a < source.num_agents(e); ++a) {
      const int w = NumWindows(source.num_rows(e), H, 1);
      if (w > 0) im.validation_items.push_back({e, a, w});
    }
  }
  if (im.train_items.empty())
    throw std::invalid_argument(fmt::format(
        "LSTM training: no training window (every episode is shorter than H + 1 = {} rows)", H + 1));
  // A feature that never varies (e.g. the neighbour flag with two agents) keeps std 1.
  LstmNormalization& nz = model_->normalization;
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

  // Initialisation: U(−1/√H, 1/√H) for the LSTM weights, forget-gate bias 1, a small
  // output layer so the untrained model starts near "increment + mean change".
  SplitMix64 init_rng(settings.seed);
  LstmModel& m = *model_;
  const int n = config.hidden;
  const double a = 1.0 / std::sqrt(static_cast<double>(n));
  double* p = m.params().data();
  for (int l = 0; l < m.num_layers(); ++l) {
    for (int64_t i = m.w_offset(l); i < m.b_offset(l); ++i) p[i] = a * (2.0 * init_rng.Uniform() - 1.0);
    for (int i = 0; i < 4 * n; ++i) p[m.b_offset(l) + i] = (i >= n && i < 2 * n) ? 1.0 : 0.0;
  }
  for (int64_t i = m.out_w_offset(); i < m.out_b_offset(); ++i)
    p[i] = 0.1 * a * (2.0 * init_rng.Uniform() - 1.0);
  p[m.out_b_offset()] = p[m.out_b_offset() + 1] = 0.0;

  const int64_t np = m.num_params();
  im.grad = Eigen::VectorXd::Zero(np);
  im.adam_m = Eigen::VectorXd::Zero(np);
  im.adam_v = Eigen::VectorXd::Zero(np);
  const int chunks = std::min(settings.gradient_chunks, settings.batch_size);
  im.chunk_grad.assign(chunks, Eigen::VectorXd::Zero(np));
  im.chunk_loss.assign(chunks, 0.0);
  im.sequences.resize(settings.batch_size);
}

LstmTrainer::~LstmTrainer() = default;

double LstmTrainer::TrainEpoch(const std::function<void(int64_t, int64_t)>& progress,
                               const std::atomic<bool>* cancel) {
  Impl& im = *impl_;
  const LstmTrainSettings& s = im.s;
  LstmModel& m = *model_;
  ++epoch_;
  std::vector<Impl::Item> items = im.train_items;
  SplitMix64 rng(s.seed + 0x9E3779B97F4A7C15ULL * static_cast<uint64_t>(epoch_));
  Shuffle(items, rng);

  const int64_t total = static_cast<int64_t>(items.size());
  const double lr = s.learning_rate * std::pow(s.learning_rate_decay, epoch_ - 1);
  double loss_sum = 0.0;
  int64_t windows_sum = 0;
  for (int64_t b0 = 0; b0 < total; b0 += s.batch_size) {
    if (cancel != nullptr && cancel->load()) break;
    const int count = static_cast<int>(std::min<int64_t>(s.batch_size, total - b0));
    int64_t windows = 0;
    for (int i = 0; i < count; ++i) {
      const Impl::Item& it = items[b0 + i];
      MakeAgentSequence(im.Episode(it.episode), it.agent, m.config().dt, im.sequences[i]);
      windows += it.windows;
    }
    // Fixed partition of the batch by position: chunk c holds items [c·count/C, (c+1)·count/C).
    const int chunks = std::min<int>(static_cast<int>(im.chunk_grad.size()), count);
    const double scale = 1.0 / static_cast<double>(windows);
    [[maybe_unused]] int loop_start = 0, loop_done = 0;
    ENDOCP_HAND_OFF(&loop_start);
    im.arena.execute([&] {
      tbb::parallel_for(
          tbb::blocked_range<int>(0, chunks, 1),
          TbbBody([&](const tbb::blocked_range<int>& r) {
            ENDOCP_RECEIVE(&loop_start);
            LstmSequenceGraph& graph = im.graphs.local();
            for (int c = r.begin(); c < r.end(); ++c) {
              im.chunk_grad[c].setZero();
              double l = 0.0;
              const int begin = c * count / chunks, end = (c + 1) * count / chunks;
              for (int i = begin; i < end; ++i)
                l += graph.Run(m, im.sequences[i], s.horizon, s.history, s.window_stride, scale,
                               im.chunk_grad[c].data());
              im.chunk_loss[c] = l;
            }
            ENDOCP_HAND_OFF(&loop_done);
          }),
          tbb::simple_partitioner());
    });
    ENDOCP_RECEIVE(&loop_done);
    im.grad.setZero();
    double batch_loss = 0.0;
    for (int c = 0; c < chunks; ++c) {
      im.grad += im.chunk_grad[c];
      batch_loss += im.chunk_loss[c];
    }
    loss_sum += batch_loss;
    windows_sum += windows;

    // Global-norm clipping, then Adam. A non-finite batch gradient is skipped, never applied.
    const double norm = im.grad.norm();
    if (std::isfinite(norm)) {
      if (s.clip_norm > 0 && norm > s.clip_norm) im.grad *= s.clip_norm / norm;
      ++im.adam_step;
      im.adam_m = s.beta1 * im.adam_m + (1.0 - s.beta1) * im.grad;
      im.adam_v = s.beta2 * im.adam_v + (1.0 - s.beta2) * im.grad.cwiseAbs2();
      const double c1 = 1.0 - std::pow(s.beta1, static_cast<double>(im.adam_step));
      const double c2 = 1.0 - std::pow(s.beta2, static_cast<double>(im.adam_step));
      m.params().array() -= lr * (im.adam_m.array() / c1) /
                            ((im.adam_v.array() / c2).sqrt() + s.adam_epsilon);
    }
    if (progress) progress(b0 + count, total);
  }
  return windows_sum > 0 ? loss_sum / windows_sum : 0.0;
}

LstmTrainer::OptimizerState LstmTrainer::SaveState() const {
  return {epoch_, model_->params(), impl_->adam_m, impl_->adam_v, impl_->adam_step};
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
  impl_->adam_m = st.adam_m;
  impl_->adam_v = st.adam_v;
  impl_->adam_step = st.adam_step;
}

double LstmTrainer::ValidationLoss() {
  Impl& im = *impl_;
  const LstmModel& m = *model_;
  const int64_t total = static_cast<int64_t>(im.validation_items.size());
  if (total == 0) return std::numeric_limits<double>::quiet_NaN();
  double loss = 0.0;
  int64_t windows = 0;
  const int block = static_cast<int>(im.sequences.size());
  im.item_loss.resize(block);
  for (int64_t b0 = 0; b0 < total; b0 += block) {
    const int count = static_cast<int>(std::min<int64_t>(block, total - b0));
    for (int i = 0; i < count; ++i) {
      const Impl::Item& it = im.validation_items[b0 + i];
      MakeAgentSequence(im.Episode(it.episode), it.agent, m.config().dt, im.sequences[i]);
      windows += it.windows;
    }
    [[maybe_unused]] int loop_start = 0, loop_done = 0;
    ENDOCP_HAND_OFF(&loop_start);
    im.arena.execute([&] {
      tbb::parallel_for(
          tbb::blocked_range<int>(0, count, 1),
          TbbBody([&](const tbb::blocked_range<int>& r) {
            ENDOCP_RECEIVE(&loop_start);
            LstmSequenceGraph& graph = im.graphs.local();
            for (int i = r.begin(); i < r.end(); ++i)
              im.item_loss[i] = graph.Run(m, im.sequences[i], im.s.horizon, 0, 1, 1.0, nullptr);
            ENDOCP_HAND_OFF(&loop_done);
          }),
          tbb::simple_partitioner());
    });
    ENDOCP_RECEIVE(&loop_done);
    for (int i = 0; i < count; ++i) loss += im.item_loss[i];
  }
  return windows > 0 ? loss / windows : std::numeric_limits<double>::quiet_NaN();
}

LstmTrainResult TrainLstm(TrajectorySource& source, const LstmTrainSettings& settings,
                          const std::function<void(const LstmEpochReport&)>& on_epoch,
                          const std::function<void(int64_t, int64_t)>& on_batch,
                          const std::atomic<bool>* cancel, const LstmTrainCheckpoint* resume_from,
                          const std::function<void(const LstmTrainCheckpoint&)>& on_checkpoint) {
  const Stopwatch total;
  LstmTrainer trainer(source, settings);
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
    if (cancel != nullptr && cancel->load()) {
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
