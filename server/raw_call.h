// Unary methods registered raw (ByteBuffer in and out). The server parses the request itself,
// so undecodable bytes get INVALID_ARGUMENT naming the message type (gRPC's generated handler
// answers them with an empty UNIMPLEMENTED), and the response is serialized when the call ends.
//
// A service derives from its generated CallbackService and, in its constructor, replaces each
// unary method with RegisterRawUnary<Req, Resp>(this, "Method", handler); the handler gets a
// UnaryCall that owns the request and response and ends the call with Done(status), from any
// thread, exactly once.
#pragma once

#include <google/protobuf/descriptor.h>
#include <grpcpp/grpcpp.h>
#include <grpcpp/impl/codegen/server_callback_handlers.h>

#include <string>
#include <utility>

#include "core/common/status.h"
#include "server/convert.h"

namespace locd::server {

template <class Req, class Resp>
class UnaryCall final : public grpc::ServerUnaryReactor {
 public:
  UnaryCall(grpc::CallbackServerContext* ctx, grpc::ByteBuffer* out) : ctx_(ctx), out_(out) {}
  UnaryCall(const UnaryCall&) = delete;
  UnaryCall& operator=(const UnaryCall&) = delete;

  grpc::CallbackServerContext* ctx() const { return ctx_; }
  Req req;
  Resp resp;

  // Ends the call; `resp` is sent iff `st` is OK.
  void Done(const Status& st) {
    if (st.ok()) {
      bool own = false;
      grpc::Status s = grpc::SerializationTraits<Resp>::Serialize(resp, out_, &own);
      if (!s.ok()) {
        Finish(s);
        return;
      }
    }
    Finish(ToGrpc(st));
  }
  void OnDone() override { delete this; }

 private:
  grpc::CallbackServerContext* const ctx_;
  grpc::ByteBuffer* const out_;
};

// Replaces method `method` of `service` (a generated CallbackService) by a raw handler that
// parses Req and calls handler(UnaryCall<Req, Resp>*).
template <class Req, class Resp, class Service, class Handler>
void RegisterRawUnary(Service* service, const std::string& full_service, const char* method, Handler handler) {
  const auto* sd = google::protobuf::DescriptorPool::generated_pool()->FindServiceByName(full_service);
  const auto* md = sd != nullptr ? sd->FindMethodByName(method) : nullptr;
  GPR_ASSERT(md != nullptr);
  service->MarkRaw(md->index(),
                   new grpc::internal::CallbackUnaryHandler<grpc::ByteBuffer, grpc::ByteBuffer>(
                       [handler = std::move(handler)](grpc::CallbackServerContext* ctx, const grpc::ByteBuffer* in,
                                                      grpc::ByteBuffer* out) -> grpc::ServerUnaryReactor* {
                         auto* call = new UnaryCall<Req, Resp>(ctx, out);
                         Status st = ParseRequest(in, &call->req);
                         if (!st.ok()) {
                           call->Done(st);
                           return call;
                         }
                         handler(call);
                         return call;
                       }));
}

// Base for a service whose methods are registered raw: exposes the protected registration.
template <class Generated>
class RawService : public Generated {
 public:
  void MarkRaw(int index, grpc::internal::MethodHandler* handler) { this->MarkMethodRawCallback(index, handler); }
};

}  // namespace locd::server
