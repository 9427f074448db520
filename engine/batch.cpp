#include "engine/batch.h"

#include <exception>
#include <memory>
#include <mutex>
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

BatchResult RunBatch(const EpisodeSettings& episode, const SolverSettings& solver,
                     const PredictorSettings& predictor, const BatchSettings& batch,
                     EpisodeSetWriter* writer, const ProgressCallback& progress,
                     const std::atomic<bool>* cancel) {
  episode.Validate();
  if (batch.num_episodes < 1) throw std::invalid_argument("episodes must be >= 1");
  if (batch.first_episode < 0 || batch.first_episode >= batch.num_episodes)
    throw std::invalid_argument("first episode must be in [0, episodes)");
  if (batch.threads < 0) throw std::invalid_argument("threads must be >= 0");
  const int threads = batch.threads > 0 ? batch.threads : tbb::info::default_concurrency();
  const int live = batch.live_episodes > 0 ? batch.live_episodes : 2 * threads;
  const int queue_cap = batch.write_queue > 0 ? batch.write_queue : 2 * threads;

  // Record pool: every record is in the pipeline (< live), in the write queue (≤ queue_cap)
  // or with the writer (≤ 1), so a free one always exists when the input stage asks.
  std::vector<EpisodeRecord> pool(static_cast<size_t>(live + queue_cap + 1));
  tbb::concurrent_bounded_queue<EpisodeRecord*> free_records;
  for (EpisodeRecord& r : pool) {
    EpisodeWorker::AllocateRecord(episode, r);
    free_records.push(&r);
  }
  tbb::concurrent_bounded_queue<EpisodeRecord*> to_write;
  to_write.set_capacity(queue_cap);

  BatchResult result;
  result.threads = threads;
  std::atomic<bool> writer_failed{false};
  std::exception_ptr writer_error;

  // The single writer: HDF5 calls and metric accumulation happen only here, in index order.
  std::thread writer_thread([&] {
    for (;;) {
      EpisodeRecord* rec = nullptr;
      to_write.pop(rec);
      if (rec == nullptr) break;
      ENDOCP_RECEIVE(rec);
      if (!writer_failed.load()) {
        try {
          if (writer != nullptr) writer->Append(*rec);
          result.metrics.Add(*rec);
          ++result.episodes_done;
          if (progress)
            progress(batch.first_episode + result.episodes_done, batch.num_episodes, result.metrics);
        } catch (...) {
          writer_error = std::current_exception();
          writer_failed.store(true);
        }
      }
      ENDOCP_HAND_OFF(rec);
      free_records.push(rec);
    }
  });

  const Stopwatch clock;
  std::exception_ptr pipeline_error;
  try {
    tbb::enumerable_thread_specific<std::unique_ptr<EpisodeWorker>> workers;
    int64_t next = batch.first_episode;
    tbb::task_arena arena(threads);
    // Annotation addresses: state built before the pipeline starts, and everything the
    // stages did before parallel_pipeline returns (workers are destroyed on this thread).
    [[maybe_unused]] int pipeline_setup = 0, pipeline_done = 0;
    ENDOCP_HAND_OFF(&pipeline_setup);
    arena.execute([&] {
      tbb::parallel_pipeline(
          static_cast<size_t>(live),
          tbb::make_filter<void, EpisodeRecord*>(
              tbb::filter_mode::serial_in_order,
              TbbBody([&](tbb::flow_control& fc) -> EpisodeRecord* {
                ENDOCP_RECEIVE(&pipeline_setup);
                ENDOCP_RECEIVE(&next);  // serial stage: the previous run may be elsewhere
                if (next >= batch.num_episodes || writer_failed.load() ||
                    (cancel != nullptr && cancel->load())) {
                  fc.stop();
                  ENDOCP_HAND_OFF(&next);
                  ENDOCP_HAND_OFF(&pipeline_done);
                  return nullptr;
                }
                EpisodeRecord* rec = nullptr;
                free_records.pop(rec);
                ENDOCP_RECEIVE(rec);
                rec->episode_index = next++;
                ENDOCP_HAND_OFF(&next);
                ENDOCP_HAND_OFF(rec);
                ENDOCP_HAND_OFF(&pipeline_done);
                return rec;
              })) &
              tbb::make_filter<EpisodeRecord*, EpisodeRecord*>(
                  tbb::filter_mode::parallel,
                  TbbBody([&](EpisodeRecord* rec) {
                    ENDOCP_RECEIVE(&pipeline_setup);
                    ENDOCP_RECEIVE(rec);
                    std::unique_ptr<EpisodeWorker>& w = workers.local();
                    if (!w) w = std::make_unique<EpisodeWorker>(episode, solver, predictor);
                    w->Run(rec->episode_index, *rec);
                    ENDOCP_HAND_OFF(rec);
                    ENDOCP_HAND_OFF(&pipeline_done);
                    return rec;
                  })) &
              tbb::make_filter<EpisodeRecord*, void>(
                  tbb::filter_mode::serial_in_order,
                  TbbBody([&](EpisodeRecord* rec) {
                    ENDOCP_RECEIVE(rec);
                    ENDOCP_HAND_OFF(rec);
                    to_write.push(rec);
                    ENDOCP_HAND_OFF(&pipeline_done);
                  })));
    });
    ENDOCP_RECEIVE(&pipeline_done);
  } catch (...) {
    pipeline_error = std::current_exception();
  }
  to_write.push(nullptr);
  writer_thread.join();
  result.wall_time_s = clock.Seconds();
  if (pipeline_error) std::rethrow_exception(pipeline_error);
  if (writer_error) std::rethrow_exception(writer_error);
  result.cancelled = batch.first_episode + result.episodes_done < batch.num_episodes;
  return result;
}

}  // namespace endocp
