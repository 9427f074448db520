#include "engine/batch.h"

#include <exception>
#include <memory>
#include <stdexcept>
#include <thread>
#include <vector>

#include <tbb/concurrent_queue.h>
#include <tbb/enumerable_thread_specific.h>
#include <tbb/info.h>
#include <tbb/parallel_pipeline.h>
#include <tbb/task_arena.h>

#include "common/stopwatch.h"
#include "common/tsan_annotations.h"
#include "engine/h5_output.h"

namespace endocp {
namespace {

// One episode in flight: its record and, when the writer takes its chunks compressed, the
// chunks the episode completes (staged in order, compressed in the parallel stage).
struct Slot {
  EpisodeRecord record;
  std::unique_ptr<EpisodeChunks> chunks;  // null: the writer is given Append only
};

// Every slot is in the pipeline (< live), in the write queue (≤ its capacity) or with
// the writer (≤ 1), so a pool of live + capacity + 1 always has a free one when the first
// stage asks. Take and Return mark the hand-off that the uninstrumented queue makes.
class SlotPool {
 public:
  SlotPool(const EpisodeSettings& episode, EpisodeSetWriter* writer, int size)
      : slots_(static_cast<size_t>(size)) {
    for (Slot& s : slots_) {
      EpisodeWorker::AllocateRecord(episode, s.record);
      if (writer != nullptr) s.chunks = writer->NewChunks();
      free_.push(&s);
    }
  }
  // Whether the writer's chunks are staged and compressed in the pipeline.
  bool staged() const { return !slots_.empty() && slots_[0].chunks != nullptr; }
  Slot* Take() {  // blocks until a slot is free
    Slot* slot = nullptr;
    free_.pop(slot);
    ENDOCP_RECEIVE(slot);
    return slot;
  }
  void Return(Slot* slot) {
    ENDOCP_HAND_OFF(slot);
    free_.push(slot);
  }

 private:
  std::vector<Slot> slots_;
  tbb::concurrent_bounded_queue<Slot*> free_;
};

// The single writer: one thread, fed in index order through a bounded queue, makes every
// HDF5 call and accumulates the metrics. After the first exception it only returns
// records to the pool; the exception is rethrown by RethrowError once the thread stopped.
class WriterThread {
 public:
  WriterThread(EpisodeSetWriter* sink, const ProgressCallback& progress,
               const BatchSettings& batch, int queue_capacity, SlotPool& pool)
      : sink_(sink), progress_(progress), first_(batch.first_episode),
        total_(batch.end_episode), pool_(pool) {
    queue_.set_capacity(queue_capacity);
    thread_ = std::thread([this] { Loop(); });
  }
  ~WriterThread() { Stop(); }

  void Push(Slot* slot) {  // blocks while the queue is full
    ENDOCP_HAND_OFF(slot);
    queue_.push(slot);
  }
  bool failed() const { return failed_.load(); }
  // Lets the thread write what is queued, and waits for it.
  void Stop() {
    if (!thread_.joinable()) return;
    queue_.push(nullptr);
    thread_.join();
  }
  // After Stop.
  void RethrowError() const {
    if (error_) std::rethrow_exception(error_);
  }
  const AggregateMetrics& metrics() const { return metrics_; }
  int64_t written() const { return written_; }

 private:
  void Loop() {
    for (;;) {
      Slot* slot = nullptr;
      queue_.pop(slot);
      if (slot == nullptr) break;
      ENDOCP_RECEIVE(slot);
      if (!failed_.load()) {
        try {
          Write(*slot);
        } catch (...) {
          error_ = std::current_exception();
          failed_.store(true);
        }
      }
      pool_.Return(slot);
    }
  }
  void Write(Slot& slot) {
    const EpisodeRecord& rec = slot.record;
    if (sink_ != nullptr) {
      if (slot.chunks) {
        sink_->AppendStaged(rec, *slot.chunks);
      } else {
        sink_->Append(rec);
      }
    }
    metrics_.Add(rec);
    ++written_;
    if (progress_) progress_(first_ + written_, total_, metrics_);
  }

  EpisodeSetWriter* const sink_;
  const ProgressCallback& progress_;
  const int64_t first_, total_;
  SlotPool& pool_;
  tbb::concurrent_bounded_queue<Slot*> queue_;
  std::atomic<bool> failed_{false};
  std::exception_ptr error_;
  AggregateMetrics metrics_;
  int64_t written_ = 0;
  std::thread thread_;  // last: starts once everything it uses exists
};

// TSan hand-off addresses of one pipeline run: `setup` publishes the state built before it
// starts, `done` everything the stages did before parallel_pipeline returns (the workers
// are destroyed on the calling thread).
struct PipelineMarks {
  int setup = 0;
  int done = 0;
};

using Workers = tbb::enumerable_thread_specific<std::unique_ptr<EpisodeWorker>>;

// The stages are filter bodies, which TBB copies: each holds only references to state that
// lives outside it (the next index, the pool, the workers, the writer).

// Serial, in order: the next episode index on a free slot, or the end of the input once
// every episode is issued, the writer has failed or `cancel` is set.
class IssueEpisode {
 public:
  IssueEpisode(int64_t& next, int64_t end, const std::atomic<bool>* cancel,
               const WriterThread& writer, SlotPool& pool, PipelineMarks& marks)
      : next_(next), end_(end), cancel_(cancel), writer_(writer), pool_(pool), marks_(marks) {}

  Slot* operator()(tbb::flow_control& fc) const {
    ENDOCP_RECEIVE(&marks_.setup);
    ENDOCP_RECEIVE(&next_);  // serial stage: the previous run may have been on another thread
    if (next_ >= end_ || writer_.failed() || (cancel_ != nullptr && cancel_->load())) {
      fc.stop();
      ENDOCP_HAND_OFF(&next_);
      ENDOCP_HAND_OFF(&marks_.done);
      return nullptr;
    }
    Slot* slot = pool_.Take();
    slot->record.episode_index = next_++;
    ENDOCP_HAND_OFF(&next_);
    ENDOCP_HAND_OFF(slot);
    ENDOCP_HAND_OFF(&marks_.done);
    return slot;
  }

 private:
  int64_t& next_;
  const int64_t end_;
  const std::atomic<bool>* const cancel_;
  const WriterThread& writer_;
  SlotPool& pool_;
  PipelineMarks& marks_;
};

// Parallel: runs the episode on this thread's worker, built on the thread's first episode.
class RunEpisode {
 public:
  RunEpisode(const EpisodeSettings& episode, const SolverSettings& solver,
             const PredictorSettings& predictor, Workers& workers, PipelineMarks& marks)
      : episode_(episode), solver_(solver), predictor_(predictor), workers_(workers),
        marks_(marks) {}

  Slot* operator()(Slot* slot) const {
    ENDOCP_RECEIVE(&marks_.setup);
    ENDOCP_RECEIVE(slot);
    std::unique_ptr<EpisodeWorker>& w = workers_.local();
    if (!w) w = std::make_unique<EpisodeWorker>(episode_, solver_, predictor_);
    w->Run(slot->record.episode_index, slot->record);
    ENDOCP_HAND_OFF(slot);
    ENDOCP_HAND_OFF(&marks_.done);
    return slot;
  }

 private:
  const EpisodeSettings& episode_;
  const SolverSettings& solver_;
  const PredictorSettings& predictor_;
  Workers& workers_;
  PipelineMarks& marks_;
};

// Serial, in order: copies the episode's rows into the writer's chunk buffers and moves
// the chunks that fill into the slot (a memcpy; the writer's row count needs the order).
class StageChunks {
 public:
  StageChunks(EpisodeSetWriter* writer, PipelineMarks& marks) : writer_(writer), marks_(marks) {}

  Slot* operator()(Slot* slot) const {
    ENDOCP_RECEIVE(slot);
    ENDOCP_RECEIVE(writer_);  // serial stage: the writer's stage state moves between threads
    writer_->Stage(slot->record, *slot->chunks);
    ENDOCP_HAND_OFF(writer_);
    ENDOCP_HAND_OFF(slot);
    ENDOCP_HAND_OFF(&marks_.done);
    return slot;
  }

 private:
  EpisodeSetWriter* const writer_;
  PipelineMarks& marks_;
};

// Parallel: compresses the slot's chunks (shuffle, deflate, Fletcher-32), so the single
// writer only stores bytes.
class EncodeChunks {
 public:
  explicit EncodeChunks(PipelineMarks& marks) : marks_(marks) {}

  Slot* operator()(Slot* slot) const {
    ENDOCP_RECEIVE(slot);
    slot->chunks->Encode();
    ENDOCP_HAND_OFF(slot);
    ENDOCP_HAND_OFF(&marks_.done);
    return slot;
  }

 private:
  PipelineMarks& marks_;
};

// Serial, in order: hands the finished slot to the writer, so records arrive there in
// index order.
class QueueForWriter {
 public:
  QueueForWriter(WriterThread& writer, PipelineMarks& marks) : writer_(writer), marks_(marks) {}

  void operator()(Slot* slot) const {
    ENDOCP_RECEIVE(slot);
    writer_.Push(slot);
    ENDOCP_HAND_OFF(&marks_.done);
  }

 private:
  WriterThread& writer_;
  PipelineMarks& marks_;
};

// Episodes first … E − 1 through issue → run → [stage → encode →] queue, on `threads`
// threads with at most `live` in flight. Rethrows the first exception of a stage.
void RunPipeline(const EpisodeSettings& episode, const SolverSettings& solver,
                 const PredictorSettings& predictor, const BatchSettings& batch, int threads,
                 int live, const std::atomic<bool>* cancel, EpisodeSetWriter* sink,
                 SlotPool& pool, WriterThread& writer) {
  Workers workers;
  int64_t next = batch.first_episode;
  tbb::task_arena arena(threads);
  PipelineMarks marks;
  const IssueEpisode issue(next, batch.end_episode, cancel, writer, pool, marks);
  const RunEpisode run(episode, solver, predictor, workers, marks);
  const bool staged = sink != nullptr && pool.staged();
  const StageChunks stage(sink, marks);
  const EncodeChunks encode(marks);
  const QueueForWriter queue(writer, marks);
  ENDOCP_HAND_OFF(&marks.setup);
  if (staged) ENDOCP_HAND_OFF(sink);
  using tbb::filter_mode;
  arena.execute([&] {
    tbb::filter<void, Slot*> produce =
        tbb::make_filter<void, Slot*>(filter_mode::serial_in_order, TbbBody(issue)) &
        tbb::make_filter<Slot*, Slot*>(filter_mode::parallel, TbbBody(run));
    if (staged) {
      produce = produce &
                tbb::make_filter<Slot*, Slot*>(filter_mode::serial_in_order, TbbBody(stage)) &
                tbb::make_filter<Slot*, Slot*>(filter_mode::parallel, TbbBody(encode));
    }
    tbb::parallel_pipeline(
        static_cast<size_t>(live),
        produce & tbb::make_filter<Slot*, void>(filter_mode::serial_in_order, TbbBody(queue)));
  });
  ENDOCP_RECEIVE(&marks.done);
}

void CheckBatch(const EpisodeSettings& episode, const BatchSettings& batch) {
  episode.Validate();
  if (batch.end_episode < 1) throw std::invalid_argument("episodes must be >= 1");
  if (batch.first_episode < 0 || batch.first_episode >= batch.end_episode)
    throw std::invalid_argument("first episode must be in [0, episodes)");
  if (batch.threads < 0) throw std::invalid_argument("threads must be >= 0");
}

}  // namespace

int BatchThreads(int requested) {
  return requested > 0 ? requested : tbb::info::default_concurrency();
}

BatchResult RunBatch(const BatchRun& run, EpisodeSetWriter* writer,
                     const ProgressCallback& progress, const std::atomic<bool>* cancel) {
  const EpisodeSettings& episode = run.episode;
  const SolverSettings& solver = run.solver;
  const PredictorSettings& predictor = run.predictor;
  const BatchSettings& batch = run.batch;
  CheckBatch(episode, batch);
  const int threads = BatchThreads(batch.threads);
  // 4 per thread: the stages after `run` are in order, so a long episode holds back the
  // ones issued after it; with 2 per thread a 2-thread run with writing idled about 10 %
  // of its time waiting for a token (docs/performance.md, "Parallel compression").
  const int live = batch.live_episodes > 0 ? batch.live_episodes : 4 * threads;
  const int queue_cap = batch.write_queue > 0 ? batch.write_queue : 2 * threads;

  SlotPool pool(episode, writer, live + queue_cap + 1);
  WriterThread writer_thread(writer, progress, batch, queue_cap, pool);
  const Stopwatch clock;
  std::exception_ptr pipeline_error;
  try {
    RunPipeline(episode, solver, predictor, batch, threads, live, cancel, writer, pool,
                writer_thread);
  } catch (...) {
    pipeline_error = std::current_exception();
  }
  writer_thread.Stop();

  BatchResult result;
  result.threads = threads;
  result.wall_time_s = clock.Seconds();
  if (pipeline_error) std::rethrow_exception(pipeline_error);
  writer_thread.RethrowError();
  result.metrics = writer_thread.metrics();
  result.episodes_done = writer_thread.written();
  result.cancelled = batch.first_episode + result.episodes_done < batch.end_episode;
  return result;
}

}  // namespace endocp
