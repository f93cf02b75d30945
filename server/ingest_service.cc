// locd.v1.Ingest: validation of event batches and the stream/unary reactors.
//
// Validation (all or nothing per batch) runs in the reaction: names, size, device lookup,
// every event through core Resolve(), plus pre-checks of duplicates and of the reorder window
// against the values the device's worker last published. The batch then goes to the Engine;
// its acknowledgement comes back on a worker thread.
#include <grpcpp/grpcpp.h>

#include <chrono>
#include <cstdio>
#include <deque>
#include <limits>
#include <memory>
#include <mutex>
#include <unordered_map>

#include "locd/v1/ingest.grpc.pb.h"
#include "server/ordering.h"
#include "server/catalog.h"
#include "proto/convert/convert.h"
#include "server/convert.h"
#include "server/ingest.h"
#include "server/metrics.h"
#include "server/quota.h"
#include "server/engine.h"
#include "server/names.h"
#include "server/raw_call.h"
#include "server/services.h"
#include "server/stream_registry.h"

namespace locd::server {
namespace {

// The edge half of validation: authorization and the proto -> core conversion. The rest is the
// gRPC-free ValidateBatch (server/ingest.h).
StatusOr<std::shared_ptr<ValidatedBatch>> ValidateProtoBatch(grpc::CallbackServerContext* ctx, const ServiceEnv& env,
                                                             const v1::EventBatch& b) {
  LOCD_ASSIGN_OR_RETURN(SiteName sn, ParseSiteName(b.site(), "site"));
  LOCD_RETURN_IF_ERROR(Authorize(ctx, env, sn.tenant, Access::kIngest));
  LOCD_RETURN_IF_ERROR(CheckBatchSize(static_cast<size_t>(b.events_size()), env.max_batch_events));
  LOCD_ASSIGN_OR_RETURN(auto site, env.catalog->FindSite(sn.tenant, sn.site));
  LOCD_RETURN_IF_ERROR(site->usage->TakeIngestTokens(b.events_size()));
  IngestBatch in;
  in.site = site->name;
  in.batch_id = b.batch_id();
  in.flush = b.flush();
  in.events.resize(static_cast<size_t>(b.events_size()));
  for (int i = 0; i < b.events_size(); ++i) {
    const v1::Event& pe = b.events(i);
    IngestEvent& e = in.events[static_cast<size_t>(i)];
    e.device = pe.device();
    e.seq = pe.seq();
    auto ev = convert::EventFromProto(pe, &e.t_ns);
    if (ev.ok())
      e.ev = std::move(ev).value();
    else
      e.error = ev.status();  // reported by ValidateBatch unless the event is a resent duplicate
  }
  IngestLimits limits;
  limits.max_batch_events = env.max_batch_events;
  limits.reorder_window_ns = env.engine->options().pipeline.reorder_window_ns;
  limits.now_ns = WallNowNs();
  limits.max_clock_skew_ns = env.max_clock_skew_ns;
  limits.max_seq_gap = env.max_seq_gap;
  return ValidateBatch(std::move(in), *site, limits);
}

int64_t SteadyNowNs() {
  return std::chrono::duration_cast<std::chrono::nanoseconds>(std::chrono::steady_clock::now().time_since_epoch())
      .count();
}

// The tenant's batch and event counters of a batch the engine took (read before SubmitBatch:
// the shards own the batch afterwards). Nothing is copied or counted without metrics.
struct AcceptedCount {
  AcceptedCount(const ValidatedBatch& b, const Metrics* metrics)
      : usage(metrics != nullptr ? b.usage : nullptr), events(b.events.size()) {}
  void Add() const {
    if (usage == nullptr) return;
    usage->ingest_batches.fetch_add(1, std::memory_order_relaxed);
    usage->ingest_events.fetch_add(events, std::memory_order_relaxed);
  }
  std::shared_ptr<TenantUsage> usage;
  uint64_t events;
};

void FillAck(const IngestResult& r, uint32_t pre_duplicates, v1::IngestAck* ack) {
  ack->set_batch_id(r.batch_id);
  if (!r.status.ok()) {
    ack->set_error_code(GrpcCode(r.status.code()));
    ack->set_error_message(r.status.message());
    return;
  }
  for (const auto& d : r.devices) {
    auto* a = ack->add_devices();
    a->set_device(d.device);
    a->set_accepted_seq(d.accepted_seq);
    a->set_applied_seq(d.applied_seq);
    a->set_buffered(d.buffered);
  }
  ack->set_accepted(r.accepted);
  ack->set_duplicates(r.duplicates + pre_duplicates);
  ack->set_rejected_count(r.rejected);
  for (const auto& rej : r.rejected_list) {
    auto* x = ack->add_rejected();
    x->set_device(rej.device);
    x->set_seq(rej.seq);
    x->set_code(GrpcCode(rej.status.code()));
    x->set_message(rej.status.message());
  }
}

// One reactor per StreamEvents call: reads batches (at most max_inflight_batches ahead of
// their acks), writes one ack per batch in batch order, one write in flight. The method is
// registered raw: a message that does not decode as an EventBatch ends the stream with
// INVALID_ARGUMENT once the batches before it are acked (nothing after it is read).
class IngestStream final : public grpc::ServerBidiReactor<grpc::ByteBuffer, grpc::ByteBuffer>, public ClosableStream {
 public:
  IngestStream(const ServiceEnv& env, grpc::CallbackServerContext* ctx)
      : env_(env), ctx_(ctx), handle_(std::make_shared<StreamHandle>(this)) {
    env_.streams->Add(handle_);
    auto p = Authenticate(ctx_, env_);
    if (p.ok() && env_.shutting_down != nullptr && env_.shutting_down->load())
      p = Status::Unavailable("server shutting down");
    if (!p.ok()) {
      std::lock_guard<std::mutex> l(mu_);
      closing_ = true;
      final_status_ = ToGrpc(p.status());
      MaybeFinishLocked();
      return;
    }
    std::lock_guard<std::mutex> l(mu_);
    reading_ = true;
    StartRead(&raw_req_);
  }

  void OnReadDone(bool ok) override {
    if (!ok) {
      std::lock_guard<std::mutex> l(mu_);
      reading_ = false;
      read_done_ = true;
      MaybeFinishLocked();
      return;
    }
    Status parsed = ParseRequest(&raw_req_, &req_);
    if (!parsed.ok()) {
      std::unique_lock<std::mutex> l(mu_);
      reading_ = false;
      if (!closing_) {
        closing_ = true;
        final_status_ = ToGrpc(Status::InvalidArgument(
            "message " + std::to_string(messages_ + 1) + " of the stream: " + parsed.message() +
            "; the batches before it are acknowledged, nothing after it was read"));
      }
      Pump(l);
      return;
    }
    ++messages_;
    auto slot = std::make_shared<Slot>();
    if (env_.metrics != nullptr) slot->received_ns = SteadyNowNs();
    {
      std::lock_guard<std::mutex> l(mu_);
      if (closing_ || finished_ || broken_) {
        // Shutting down or cancelled: this batch is not taken (no ack; the sender resends it).
        reading_ = false;
        MaybeFinishLocked();
        return;
      }
      inflight_.push_back(slot);
    }
    auto batch = ValidateProtoBatch(ctx_, env_, req_);
    Status st = batch.status();
    if (st.ok()) {
      const uint32_t dups = (*batch)->pre_duplicates;
      const AcceptedCount count(**batch, env_.metrics);
      st = env_.engine->SubmitBatch(*batch, [this, slot, dups](IngestResult r) {
        if (env_.metrics != nullptr) env_.metrics->ingest_apply.ObserveNs(SteadyNowNs() - slot->received_ns);
        v1::IngestAck ack;
        FillAck(r, dups, &ack);
        std::unique_lock<std::mutex> l(mu_);
        slot->ack = std::move(ack);
        slot->done = true;
        Pump(l);
      });
      if (st.ok()) count.Add();
    }
    std::unique_lock<std::mutex> l(mu_);
    if (!st.ok()) {
      slot->ack.set_batch_id(req_.batch_id());
      slot->ack.set_error_code(GrpcCode(st.code()));
      slot->ack.set_error_message(st.message());
      slot->done = true;
    }
    reading_ = false;
    Pump(l);
  }

  void OnWriteDone(bool ok) override {
    std::unique_lock<std::mutex> l(mu_);
    writing_ = false;
    if (!ok) broken_ = true;
    Pump(l);
  }

  void OnCancel() override {
    std::unique_lock<std::mutex> l(mu_);
    closing_ = true;
    final_status_ = grpc::Status::CANCELLED;
    Pump(l);
  }

  void OnDone() override {
    {
      std::lock_guard<std::mutex> l(handle_->mu);
      handle_->target = nullptr;
    }
    env_.streams->Remove(handle_);
    delete this;
  }

  void CloseForShutdown() override {
    std::unique_lock<std::mutex> l(mu_);
    if (closing_) return;
    closing_ = true;
    final_status_ = grpc::Status(grpc::StatusCode::UNAVAILABLE,
                                 "server shutting down; reconnect and resend from accepted_seq + 1");
    Pump(l);
  }

 private:
  struct Slot {
    bool done = false;
    v1::IngestAck ack;
    int64_t received_ns = 0;  // SteadyNowNs() at receipt (only with metrics)
  };

  // Starts the next write / read if possible, or finishes. Called with mu_ held via `l`;
  // releases it before calling into gRPC.
  void Pump(std::unique_lock<std::mutex>& l) {
    bool write = false, read = false;
    if (broken_) {
      while (!inflight_.empty() && inflight_.front()->done) inflight_.pop_front();
    } else if (!writing_ && !inflight_.empty() && inflight_.front()->done) {
      bool own = false;
      write_buf_.Clear();  // the previous write completed
      (void)grpc::SerializationTraits<v1::IngestAck>::Serialize(inflight_.front()->ack, &write_buf_, &own);
      if (env_.metrics != nullptr) env_.metrics->ack.ObserveNs(SteadyNowNs() - inflight_.front()->received_ns);
      inflight_.pop_front();
      writing_ = true;
      write = true;
    }
    if (!reading_ && !read_done_ && !closing_ && !broken_ && !finished_ &&
        inflight_.size() < static_cast<size_t>(env_.max_inflight_batches)) {
      reading_ = true;
      read = true;
    }
    if (!write && !read) {
      MaybeFinishLocked();
      return;
    }
    l.unlock();
    if (write) StartWrite(&write_buf_);
    if (read) StartRead(&raw_req_);
  }

  void MaybeFinishLocked() {
    if (finished_ || writing_ || !inflight_.empty()) return;
    if (!(read_done_ || closing_ || broken_)) return;
    finished_ = true;
    Finish(final_status_);
  }

  const ServiceEnv env_;
  grpc::CallbackServerContext* const ctx_;
  const std::shared_ptr<StreamHandle> handle_;
  grpc::ByteBuffer raw_req_;  // the read buffer (one read in flight)
  v1::EventBatch req_;        // raw_req_ parsed (only OnReadDone touches it)
  uint64_t messages_ = 0;     // messages decoded so far (only OnReadDone touches it)
  grpc::ByteBuffer write_buf_;  // the write buffer (one write in flight)

  std::mutex mu_;
  // Protected by mu_.
  std::deque<std::shared_ptr<Slot>> inflight_;  // batch order
  bool reading_ = false;
  bool writing_ = false;
  bool read_done_ = false;
  bool closing_ = false;
  bool broken_ = false;
  bool finished_ = false;
  grpc::Status final_status_ = grpc::Status::OK;
};

// WriteEvents is replaced by a raw handler in the constructor.
class IngestService final : public RawService<v1::Ingest::WithRawCallbackMethod_StreamEvents<v1::Ingest::Service>> {
 public:
  explicit IngestService(const ServiceEnv& env) : env_(env) {
    RegisterRawUnary<v1::EventBatch, v1::IngestAck>(this, "locd.v1.Ingest", "WriteEvents",
                                                    [this](auto* c) { WriteEvents(c); });
  }

  grpc::ServerBidiReactor<grpc::ByteBuffer, grpc::ByteBuffer>* StreamEvents(grpc::CallbackServerContext* ctx) override {
    return new IngestStream(env_, ctx);
  }

 private:
  void WriteEvents(UnaryCall<v1::EventBatch, v1::IngestAck>* c) {
    const int64_t received_ns = env_.metrics != nullptr ? SteadyNowNs() : 0;
    auto batch = ValidateProtoBatch(c->ctx(), env_, c->req);
    if (!batch.ok()) return c->Done(batch.status());
    const uint32_t dups = (*batch)->pre_duplicates;
    Metrics* const m = env_.metrics;
    const AcceptedCount count(**batch, m);
    Status st = env_.engine->SubmitBatch(*batch, [c, dups, m, received_ns](IngestResult res) {
      if (m != nullptr) m->ingest_apply.ObserveNs(SteadyNowNs() - received_ns);
      if (!res.status.ok()) return c->Done(res.status);
      FillAck(res, dups, &c->resp);
      if (m != nullptr) m->ack.ObserveNs(SteadyNowNs() - received_ns);
      c->Done(Status::Ok());
    });
    if (st.ok()) count.Add();
    if (!st.ok()) c->Done(st);
  }

  const ServiceEnv env_;
};

}  // namespace

std::unique_ptr<grpc::Service> MakeIngestService(const ServiceEnv& env) {
  return std::make_unique<IngestService>(env);
}

}  // namespace locd::server
