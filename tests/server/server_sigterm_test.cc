// SIGTERM ends the real `locd` binary cleanly (exit 0) while streams are open.
#include <netinet/in.h>
#include <signal.h>
#include <sys/socket.h>
#include <sys/wait.h>
#include <unistd.h>

#include <grpcpp/grpcpp.h>
#include <gtest/gtest.h>

#include <chrono>
#include <thread>

#include "locd/v1/admin.grpc.pb.h"
#include "locd/v1/ingest.grpc.pb.h"
#include "locd/v1/watch.grpc.pb.h"

namespace {

namespace v1 = locd::v1;

int FreePort() {
  int fd = socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  a.sin_port = 0;
  bind(fd, reinterpret_cast<sockaddr*>(&a), sizeof a);
  socklen_t len = sizeof a;
  getsockname(fd, reinterpret_cast<sockaddr*>(&a), &len);
  const int port = ntohs(a.sin_port);
  close(fd);
  return port;
}

// Waits for `pid` for at most `timeout`; returns its wait status or -1 on timeout.
int WaitPid(pid_t pid, std::chrono::milliseconds timeout) {
  const auto end = std::chrono::steady_clock::now() + timeout;
  while (std::chrono::steady_clock::now() < end) {
    int status = 0;
    if (waitpid(pid, &status, WNOHANG) == pid) return status;
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  return -1;
}

TEST(SigtermTest, EndsCleanlyWithStreamsOpen) {
  const int port = FreePort();
  const std::string addr = "127.0.0.1:" + std::to_string(port);
  const char* key = "sigterm-test-admin-key-0001";
  pid_t pid = fork();
  ASSERT_GE(pid, 0);
  if (pid == 0) {
    execl(LOCD_BINARY, LOCD_BINARY, "--ephemeral", "--listen", addr.c_str(), "--admin-key", key, "--log-level", "info",
          "--shutdown-grace-ms", "10000", static_cast<char*>(nullptr));
    _exit(127);
  }
  auto channel = grpc::CreateChannel(addr, grpc::InsecureChannelCredentials());
  ASSERT_TRUE(channel->WaitForConnected(std::chrono::system_clock::now() + std::chrono::seconds(30)));
  auto admin = v1::Admin::NewStub(channel);
  auto with_key = [&](grpc::ClientContext* c) {
    c->AddMetadata("authorization", std::string("Bearer ") + key);
  };
  {
    grpc::ClientContext c;
    with_key(&c);
    v1::CreateTenantRequest r;
    r.set_tenant_id("t");
    v1::Tenant t;
    ASSERT_TRUE(admin->CreateTenant(&c, r, &t).ok());
    grpc::ClientContext c2;
    with_key(&c2);
    v1::CreateSiteRequest cs;
    cs.set_parent("tenants/t");
    cs.set_site_id("s");
    v1::Site s;
    ASSERT_TRUE(admin->CreateSite(&c2, cs, &s).ok());
  }
  // An open watch stream and an open ingest stream that never half-closes.
  auto watch_stub = v1::Watch::NewStub(channel);
  auto wc = std::make_unique<grpc::ClientContext>();
  with_key(wc.get());
  v1::WatchRequest wr;
  wr.set_site("tenants/t/sites/s");
  auto watch = watch_stub->Watch(wc.get(), wr);
  auto ingest_stub = v1::Ingest::NewStub(channel);
  auto ic = std::make_unique<grpc::ClientContext>();
  with_key(ic.get());
  auto ingest = ingest_stub->StreamEvents(ic.get());
  v1::EventBatch b;
  b.set_site("tenants/t/sites/s");
  b.set_batch_id(7);
  ASSERT_TRUE(ingest->Write(b));
  v1::IngestAck ack;
  ASSERT_TRUE(ingest->Read(&ack));  // the stream is established and served
  EXPECT_EQ(ack.batch_id(), 7u);

  // Clients keep reading their streams (as real ones do) while the daemon shuts down.
  grpc::Status watch_status, ingest_status;
  std::thread watch_reader([&] {
    v1::WatchResponse wresp;
    while (watch->Read(&wresp)) {
    }
    watch_status = watch->Finish();
  });
  std::thread ingest_reader([&] {
    v1::IngestAck a;
    while (ingest->Read(&a)) {
    }
    ingest_status = ingest->Finish();
  });

  ASSERT_EQ(kill(pid, SIGTERM), 0);
  watch_reader.join();
  ingest_reader.join();
  // Like a client that moves on: close the connection (gRPC's graceful GOAWAY otherwise waits
  // for this client's transport to answer a PING, which a sync client only does while polling).
  watch.reset();
  ingest.reset();
  wc.reset();
  ic.reset();
  watch_stub.reset();
  ingest_stub.reset();
  admin.reset();
  channel.reset();
  const int status = WaitPid(pid, std::chrono::seconds(30));
  if (status == -1) {
    kill(pid, SIGKILL);
    waitpid(pid, nullptr, 0);
  }
  ASSERT_NE(status, -1) << "locd did not exit within 30 s of SIGTERM";
  ASSERT_TRUE(WIFEXITED(status)) << "status " << status;
  EXPECT_EQ(WEXITSTATUS(status), 0);
  // Both streams were ended by the server, telling the clients to come back.
  EXPECT_EQ(watch_status.error_code(), grpc::StatusCode::UNAVAILABLE) << watch_status.error_message();
  EXPECT_EQ(ingest_status.error_code(), grpc::StatusCode::UNAVAILABLE) << ingest_status.error_message();
}

TEST(SigtermTest, RefusesToStartWithoutKeys) {
  pid_t pid = fork();
  ASSERT_GE(pid, 0);
  if (pid == 0) {
    unsetenv("LOCD_ADMIN_KEY");
    unsetenv("LOCD_INSECURE_DEV");
    const std::string addr = "127.0.0.1:" + std::to_string(FreePort());
    execl(LOCD_BINARY, LOCD_BINARY, "--ephemeral", "--listen", addr.c_str(), "--log-level", "off", static_cast<char*>(nullptr));
    _exit(127);
  }
  const int status = WaitPid(pid, std::chrono::seconds(30));
  ASSERT_NE(status, -1);
  ASSERT_TRUE(WIFEXITED(status));
  EXPECT_EQ(WEXITSTATUS(status), 2);
}

}  // namespace
