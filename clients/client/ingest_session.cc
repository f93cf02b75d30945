#include "clients/client/ingest_session.h"

#include <algorithm>
#include <chrono>

#include "clients/client/convert.h"

namespace locd::client {

namespace v1 = locd::v1;

namespace {
int64_t SteadyNanos() {
  return std::chrono::duration_cast<std::chrono::nanoseconds>(
             std::chrono::steady_clock::now().time_since_epoch())
      .count();
}
}  // namespace

IngestSession::IngestSession(const Connection* conn, IngestOptions options)
    : conn_(conn), options_(std::move(options)) {
  pending_.set_site(options_.site);
}

IngestSession::~IngestSession() {
  if (stream_) {
    grpc::Status ignored;
    CloseStream(/*cancel=*/true, &ignored);
  }
}

uint64_t IngestSession::NextSeq(std::string_view device) const {
  std::lock_guard<std::mutex> l(mu_);
  auto it = devices_.find(device);
  return it == devices_.end() ? 1 : it->second.next_seq;
}

Status IngestSession::Add(std::string_view device, const Event& e, uint64_t* seq) {
  uint64_t s;
  {
    std::lock_guard<std::mutex> l(mu_);
    auto it = devices_.find(device);
    if (it == devices_.end()) it = devices_.emplace(std::string(device), DeviceState{}).first;
    s = it->second.next_seq++;
  }
  if (seq) *seq = s;
  convert::EventToProto(e, device, s, pending_.add_events());
  if (static_cast<size_t>(pending_.events_size()) >= options_.max_batch_events) return Flush();
  return Status::Ok();
}

Status IngestSession::AddProto(v1::Event e) {
  {
    std::lock_guard<std::mutex> l(mu_);
    auto it = devices_.find(e.device());
    if (it == devices_.end()) it = devices_.emplace(e.device(), DeviceState{}).first;
    it->second.next_seq = std::max(it->second.next_seq, e.seq() + 1);
  }
  *pending_.add_events() = std::move(e);
  if (static_cast<size_t>(pending_.events_size()) >= options_.max_batch_events) return Flush();
  return Status::Ok();
}

Status IngestSession::Send(v1::EventBatch batch, bool server_flush) {
  {
    std::lock_guard<std::mutex> l(mu_);
    const std::string* prev = nullptr;
    DeviceState* d = nullptr;
    for (const v1::Event& e : batch.events()) {
      if (!prev || *prev != e.device()) {
        auto it = devices_.find(e.device());
        if (it == devices_.end()) it = devices_.emplace(e.device(), DeviceState{}).first;
        d = &it->second;
        prev = &e.device();
      }
      d->next_seq = std::max(d->next_seq, e.seq() + 1);
    }
  }
  if (pending_.events_size() == 0) {
    pending_ = std::move(batch);
  } else {
    for (v1::Event& e : *batch.mutable_events()) *pending_.add_events() = std::move(e);
  }
  return Flush(server_flush);
}

bool IngestSession::Retryable(const grpc::Status& s) {
  switch (s.error_code()) {
    case grpc::UNAVAILABLE:
    case grpc::CANCELLED:
    case grpc::DEADLINE_EXCEEDED:
    case grpc::ABORTED:
    case grpc::INTERNAL:
    case grpc::UNKNOWN:
    case grpc::OK:  // server ended the stream early (e.g. shutting down)
      return true;
    default:
      return false;
  }
}

Status IngestSession::OpenStreamLocked() {
  auto s = std::make_unique<Stream>();
  s->ctx = conn_->NewContext(options_.site);
  s->rw = conn_->ingest().StreamEvents(s->ctx.get());
  if (!s->rw) return Status::Unavailable("cannot open Ingest.StreamEvents");
  {
    std::lock_guard<std::mutex> l(mu_);
    broken_ = false;
  }
  Stream* raw = s.get();
  s->reader = std::thread([this, raw] { ReaderLoop(raw); });
  stream_ = std::move(s);
  return Status::Ok();
}

void IngestSession::CloseStream(bool cancel, grpc::Status* status) {
  if (!stream_) return;
  if (cancel) stream_->ctx->TryCancel();
  if (stream_->reader.joinable()) stream_->reader.join();
  *status = stream_->rw->Finish();
  stream_.reset();
}

void IngestSession::ReaderLoop(Stream* s) {
  v1::IngestAck ack;
  while (s->rw->Read(&ack)) {
    OnAck(ack);
    ack.Clear();
  }
  std::lock_guard<std::mutex> l(mu_);
  broken_ = true;
  cv_.notify_all();
}

void IngestSession::OnAck(const v1::IngestAck& ack) {
  std::function<void(const v1::IngestAck&)> cb;
  {
    std::lock_guard<std::mutex> l(mu_);
    if (drop_acks_) return;
    if (inflight_.empty()) return;  // not ours (cannot happen with a conforming server)
    const Inflight& f = inflight_.front();
    if (options_.record_latencies)
      latencies_.push_back(static_cast<double>(SteadyNanos() - f.sent_ns) * 1e-9);
    ++stats_.batches_acked;
    if (ack.error_code() != 0) {
      ++stats_.batches_refused;
      stats_.events_refused += f.batch.events_size();
      if (first_error_.ok())
        first_error_ = FromGrpc(grpc::Status(static_cast<grpc::StatusCode>(ack.error_code()),
                                             ack.error_message()));
    }
    stats_.events_accepted += ack.accepted();
    stats_.duplicates += ack.duplicates();
    stats_.rejected += ack.rejected_count();
    for (const v1::DeviceAck& d : ack.devices()) {
      auto it = devices_.find(d.device());
      if (it == devices_.end()) it = devices_.emplace(d.device(), DeviceState{}).first;
      it->second.accepted = std::max(it->second.accepted, d.accepted_seq());
    }
    inflight_.pop_front();
    cv_.notify_all();
    cb = ack_cb_;
  }
  if (cb) cb(ack);
}

bool IngestSession::WriteBatch(Inflight* f) {
  if (!stream_->rw->Write(f->batch)) {
    std::lock_guard<std::mutex> l(mu_);
    broken_ = true;
    return false;
  }
  return true;
}

Status IngestSession::Lost(const std::string& why) const {
  return Status::Unavailable("ingest stream to " + conn_->options().server + " lost; " + why + " (last: " +
                             GrpcStatusString(last_stream_status_) + ")");
}

Status IngestSession::Reconnect() {
  grpc::Status st;
  CloseStream(/*cancel=*/true, &st);
  if (!st.ok()) last_stream_status_ = st;
  if (!Retryable(st)) return FromGrpc(st);
  double delay = options_.reconnect_delay_s;
  for (int attempt = 0; attempt <= options_.max_reconnects; ++attempt) {
    // Resend what was not acknowledged, minus events whose seq is now acknowledged.
    std::vector<Inflight> resend;
    {
      std::lock_guard<std::mutex> l(mu_);
      ++stats_.reconnects;
      for (Inflight& f : inflight_) {
        Inflight g;
        g.batch.set_site(f.batch.site());
        g.batch.set_batch_id(f.batch.batch_id());
        g.batch.set_flush(f.batch.flush());
        for (const v1::Event& e : f.batch.events()) {
          auto it = devices_.find(e.device());
          if (it != devices_.end() && e.seq() <= it->second.accepted) continue;
          *g.batch.add_events() = e;
        }
        if (g.batch.events_size() > 0 || g.batch.flush()) resend.push_back(std::move(g));
      }
      inflight_.clear();
    }
    if (attempt > 0) {
      const auto wake = std::chrono::steady_clock::now() + std::chrono::microseconds(static_cast<int64_t>(delay * 1e6));
      if (deadline_ && wake > *deadline_) {
        std::lock_guard<std::mutex> l(mu_);
        for (Inflight& g : resend) inflight_.push_back(std::move(g));  // kept for a later Flush()/Drain()
        return Lost("not reconnected within the drain timeout after " + std::to_string(attempt) + " attempts");
      }
      std::this_thread::sleep_until(wake);
      delay = std::min(delay * 2, 2.0);
    }
    LOCD_RETURN_IF_ERROR(OpenStreamLocked());
    bool ok = true;
    for (Inflight& g : resend) {
      Inflight* f;
      {
        std::unique_lock<std::mutex> l(mu_);
        cv_.wait(l, [&] { return inflight_.size() < options_.max_inflight_batches || broken_; });
        if (broken_) {
          // Keep the rest for the next attempt.
          inflight_.push_back(std::move(g));
          ok = false;
          continue;
        }
        g.sent_ns = SteadyNanos();
        stats_.events_resent += g.batch.events_size();
        ++stats_.batches_sent;
        inflight_.push_back(std::move(g));
        f = &inflight_.back();
      }
      if (!WriteBatch(f)) ok = false;
    }
    if (ok) return Status::Ok();
    CloseStream(/*cancel=*/true, &st);
    if (!st.ok()) last_stream_status_ = st;
    if (!Retryable(st)) return FromGrpc(st);
  }
  return Lost(std::to_string(options_.max_reconnects) + " reconnect attempts failed");
}

Status IngestSession::EnsureStream() {
  if (!stream_) {
    // No stream: the first one, or the reconnect attempts gave up with batches unacknowledged,
    // which the new stream resends first.
    bool unacked;
    {
      std::lock_guard<std::mutex> l(mu_);
      unacked = !inflight_.empty();
    }
    return unacked ? Reconnect() : OpenStreamLocked();
  }
  bool broken;
  {
    std::lock_guard<std::mutex> l(mu_);
    broken = broken_;
  }
  if (broken) return Reconnect();
  return Status::Ok();
}

Status IngestSession::Flush(bool server_flush) {
  if (pending_.events_size() == 0 && !server_flush) return EnsureStream();
  // Split the queued events into batches of at most max_batch_events.
  std::vector<v1::EventBatch> batches;
  if (static_cast<size_t>(pending_.events_size()) <= options_.max_batch_events) {
    batches.push_back(std::move(pending_));
  } else {
    auto* events = pending_.mutable_events();
    for (int i = 0; i < events->size(); i += static_cast<int>(options_.max_batch_events)) {
      v1::EventBatch b;
      const int end = std::min<int>(events->size(), i + static_cast<int>(options_.max_batch_events));
      for (int j = i; j < end; ++j) *b.add_events() = std::move(*events->Mutable(j));
      batches.push_back(std::move(b));
    }
  }
  pending_ = v1::EventBatch();
  pending_.set_site(options_.site);
  if (server_flush) batches.back().set_flush(true);

  for (size_t i = 0; i < batches.size(); ++i) {
    v1::EventBatch& b = batches[i];
    b.set_site(options_.site);
    b.set_batch_id(next_batch_id_++);
    for (;;) {
      if (Status st = EnsureStream(); !st.ok()) {
        // Not sent: the events go back to the queue, in order, for a later Flush()/Drain()
        // (their seqs are assigned; dropping them would leave a gap the server never fills).
        for (size_t k = i; k < batches.size(); ++k)
          for (v1::Event& e : *batches[k].mutable_events()) *pending_.add_events() = std::move(e);
        return st;
      }
      std::unique_lock<std::mutex> l(mu_);
      cv_.wait(l, [&] { return inflight_.size() < options_.max_inflight_batches || broken_; });
      if (!broken_) break;
    }
    Inflight* f;
    {
      std::lock_guard<std::mutex> l(mu_);
      Inflight g;
      g.batch = std::move(b);
      g.sent_ns = SteadyNanos();
      stats_.events_sent += g.batch.events_size();
      ++stats_.batches_sent;
      inflight_.push_back(std::move(g));
      f = &inflight_.back();
    }
    // A failed write leaves the batch in inflight_; the next EnsureStream() resends it.
    WriteBatch(f);
  }
  return Status::Ok();
}

Status IngestSession::Drain(double timeout_s) {
  const auto deadline = std::chrono::steady_clock::now() +
                        std::chrono::microseconds(static_cast<int64_t>(timeout_s * 1e6));
  struct ClearDeadline {
    std::optional<std::chrono::steady_clock::time_point>* d;
    ~ClearDeadline() { d->reset(); }
  } clear{&deadline_};
  deadline_ = deadline;
  LOCD_RETURN_IF_ERROR(Flush());
  for (;;) {
    {
      std::unique_lock<std::mutex> l(mu_);
      if (!cv_.wait_until(l, deadline, [&] { return inflight_.empty() || broken_; }))
        return Status::Unavailable("ingest: " + std::to_string(inflight_.size()) +
                                   " batches not acknowledged within " +
                                   std::to_string(timeout_s) + " s");
      if (inflight_.empty()) return Status::Ok();
    }
    LOCD_RETURN_IF_ERROR(EnsureStream());  // broken: reconnect and resend
  }
}

Status IngestSession::Close(double timeout_s) {
  Status st = Drain(timeout_s);
  if (!stream_) return st;
  grpc::Status gs;
  if (st.ok()) {
    stream_->rw->WritesDone();
    CloseStream(/*cancel=*/false, &gs);
  } else {
    CloseStream(/*cancel=*/true, &gs);
  }
  if (!st.ok()) return st;
  if (!gs.ok() && gs.error_code() != grpc::CANCELLED) return FromGrpc(gs);
  return Status::Ok();
}

uint64_t IngestSession::AcceptedSeq(std::string_view device) const {
  std::lock_guard<std::mutex> l(mu_);
  auto it = devices_.find(device);
  return it == devices_.end() ? 0 : it->second.accepted;
}

IngestStats IngestSession::stats() const {
  std::lock_guard<std::mutex> l(mu_);
  return stats_;
}

std::vector<double> IngestSession::TakeLatencies() {
  std::lock_guard<std::mutex> l(mu_);
  std::vector<double> out;
  out.swap(latencies_);
  return out;
}

Status IngestSession::first_error() const {
  std::lock_guard<std::mutex> l(mu_);
  return first_error_;
}

void IngestSession::set_ack_callback(std::function<void(const v1::IngestAck&)> cb) {
  std::lock_guard<std::mutex> l(mu_);
  ack_cb_ = std::move(cb);
}

void IngestSession::SetDropAcksForTest(bool drop) {
  std::lock_guard<std::mutex> l(mu_);
  drop_acks_ = drop;
}

void IngestSession::InjectDisconnectForTest() {
  if (stream_) stream_->ctx->TryCancel();
}

}  // namespace locd::client
