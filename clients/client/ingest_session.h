// IngestSession: a sender of sensor events for the devices of one site over one
// Ingest.StreamEvents stream (one device, or a gateway multiplexing many).
//
// - Add() queues an event under the device's next sequence number (1, 2, ...); Flush() sends
//   what is queued as batches of at most max_batch_events.
// - Flow control: at most max_inflight_batches batches are awaiting their ack; Flush() blocks
//   beyond that, so a slow server slows the sender instead of growing memory.
// - Acks: the server answers every batch, in order, with the highest seq accepted per device.
//   The session keeps every sent batch until its ack arrives. If the stream breaks
//   (UNAVAILABLE, connection reset, ...), the next Flush()/Drain() reconnects and resends the
//   unacknowledged batches, minus events at or below a device's acknowledged seq. The server
//   drops any resent event it had already accepted (its ack was lost), so nothing is applied
//   twice — the idea of Kafka's idempotent producer.
// - A batch the server refuses as a whole (IngestAck.error_code != 0, e.g. an unknown tag) is
//   not resent; its error is kept in first_error() and counted.
//
// Thread safety: Add/Flush/Drain/Close must be called from one thread at a time (the sender);
// stats(), AcceptedSeq(), TakeLatencies() and first_error() may be called from any thread.
// The ack callback runs on the session's reader thread.
#pragma once

#include <chrono>
#include <condition_variable>
#include <cstdint>
#include <deque>
#include <functional>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <string_view>
#include <thread>
#include <utility>
#include <vector>

#include "clients/client/connection.h"
#include "core/common/status.h"
#include "core/events/events.h"
#include "locd/v1/ingest.grpc.pb.h"

namespace locd::client {

struct IngestOptions {
  // "tenants/{tenant}/sites/{site}". Required.
  std::string site;
  // Events per EventBatch (the server's default limit is 10000).
  size_t max_batch_events = 1000;
  // Batches sent and not yet acknowledged before Flush() blocks.
  size_t max_inflight_batches = 64;
  // Consecutive failed reconnect attempts before Flush()/Drain() give up (UNAVAILABLE).
  int max_reconnects = 20;
  // First delay between reconnect attempts, doubled per failure up to 2 s.
  double reconnect_delay_s = 0.05;
  // Keep the send->ack latency of every batch (TakeLatencies()).
  bool record_latencies = false;
};

struct IngestStats {
  uint64_t events_sent = 0;      // events handed to the stream (first transmission)
  uint64_t events_resent = 0;    // events sent again after a reconnect
  uint64_t events_accepted = 0;  // sum of IngestAck.accepted
  uint64_t duplicates = 0;       // sum of IngestAck.duplicates (resent events dropped)
  uint64_t rejected = 0;         // sum of IngestAck.rejected_count
  uint64_t events_refused = 0;   // events of batches refused as a whole
  uint64_t batches_sent = 0;
  uint64_t batches_acked = 0;    // including refused ones
  uint64_t batches_refused = 0;
  uint64_t reconnects = 0;

  // Field by field (sums over sessions; what happened between two readings of one session).
  IngestStats& operator+=(const IngestStats& o) { return Combine(o, 1); }
  IngestStats& operator-=(const IngestStats& o) { return Combine(o, -1); }

 private:
  IngestStats& Combine(const IngestStats& o, int sign) {
    for (auto [a, b] : {std::pair{&events_sent, o.events_sent}, {&events_resent, o.events_resent},
                        {&events_accepted, o.events_accepted}, {&duplicates, o.duplicates}, {&rejected, o.rejected},
                        {&events_refused, o.events_refused}, {&batches_sent, o.batches_sent},
                        {&batches_acked, o.batches_acked}, {&batches_refused, o.batches_refused},
                        {&reconnects, o.reconnects}})
      *a = sign > 0 ? *a + b : *a - b;
    return *this;
  }
};

class IngestSession {
 public:
  IngestSession(const Connection* conn, IngestOptions options);
  ~IngestSession();  // cancels an open stream (does not drain: call Close() for that)

  IngestSession(const IngestSession&) = delete;
  IngestSession& operator=(const IngestSession&) = delete;

  // The seq the next Add() for `device` gets.
  uint64_t NextSeq(std::string_view device) const;
  // Queues `e` for `device` under the device's next seq; stores the seq in *seq if given.
  // Sends a batch when max_batch_events are queued (and may then block or fail like Flush()).
  Status Add(std::string_view device, const Event& e, uint64_t* seq = nullptr);
  // Queues a ready-made event (device and seq set by the caller; seq increasing per device).
  Status AddProto(locd::v1::Event e);
  // Queues the events of a ready-made batch (devices and seqs set by the caller) and sends
  // everything queued, like Flush(). The site and batch_id of `batch` are overwritten.
  Status Send(locd::v1::EventBatch batch, bool server_flush = false);
  // Number of queued events not yet sent.
  size_t pending() const { return pending_.events_size(); }

  // Sends the queued events. `server_flush` sets EventBatch.flush on the last batch (the
  // server applies the devices' buffered events at once). Blocks while the inflight window is
  // full; reconnects and resends if the stream broke. Errors: UNAVAILABLE after
  // max_reconnects failed attempts, or the stream's permanent error (UNAUTHENTICATED, ...);
  // then what it could not send is queued again (pending()), in order.
  Status Flush(bool server_flush = false);
  // Flush(), then waits until every sent batch is acknowledged. Returns UNAVAILABLE when they
  // are not acknowledged within `timeout_s`, reconnect attempts included (a server that is down
  // does not hold Drain for the whole reconnect budget).
  Status Drain(double timeout_s = 60);
  // Drain(), then half-closes the stream and waits for its status. Bounded by `timeout_s` too.
  Status Close(double timeout_s = 60);

  // Highest seq the server acknowledged as accepted for `device` (0 if none).
  uint64_t AcceptedSeq(std::string_view device) const;
  IngestStats stats() const;
  // Send->ack latencies in seconds since the last call (record_latencies only).
  std::vector<double> TakeLatencies();
  // The error of the first batch the server refused (OK if none).
  Status first_error() const;
  // Called on the reader thread for every ack, after the session's bookkeeping.
  void set_ack_callback(std::function<void(const locd::v1::IngestAck&)> cb);

  // Test hooks: while dropping, acks are discarded as if lost on the wire; a disconnect
  // cancels the current stream as if the connection had dropped.
  void SetDropAcksForTest(bool drop);
  void InjectDisconnectForTest();

 private:
  struct DeviceState {
    uint64_t next_seq = 1;
    uint64_t accepted = 0;
  };
  struct Inflight {
    locd::v1::EventBatch batch;
    int64_t sent_ns = 0;  // steady clock
  };
  struct Stream {
    std::unique_ptr<grpc::ClientContext> ctx;
    std::unique_ptr<grpc::ClientReaderWriter<locd::v1::EventBatch, locd::v1::IngestAck>> rw;
    std::thread reader;
  };

  Status EnsureStream();                 // opens a stream if none; resends after a break
  Status Reconnect();                    // closes a broken stream, opens a new one, resends
  Status Lost(const std::string& why) const;  // UNAVAILABLE naming the server, why, the last status
  void CloseStream(bool cancel, grpc::Status* status);
  Status OpenStreamLocked();             // mu_ not held
  bool WriteBatch(Inflight* f);          // false iff the stream broke
  void ReaderLoop(Stream* s);
  void OnAck(const locd::v1::IngestAck& ack);
  static bool Retryable(const grpc::Status& s);

  // Constant after construction.
  const Connection* conn_;
  const IngestOptions options_;

  // Sender thread only.
  locd::v1::EventBatch pending_;
  std::unique_ptr<Stream> stream_;
  uint64_t next_batch_id_ = 1;
  grpc::Status last_stream_status_;
  // Set by Drain() for its duration: reconnect attempts stop there.
  std::optional<std::chrono::steady_clock::time_point> deadline_;

  mutable std::mutex mu_;
  std::condition_variable cv_;
  // Protected by mu_.
  std::map<std::string, DeviceState, std::less<>> devices_;
  std::deque<Inflight> inflight_;  // sent, awaiting ack, in send order
  bool broken_ = false;            // the current stream ended (reader saw the end)
  bool drop_acks_ = false;
  IngestStats stats_;
  std::vector<double> latencies_;
  Status first_error_;
  std::function<void(const locd::v1::IngestAck&)> ack_cb_;
};

}  // namespace locd::client
