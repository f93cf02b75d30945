#include "core/filters/qekf.h"

#include <Eigen/Cholesky>

#include "core/common/byte_io.h"
#include "core/filters/rfid_common.h"
#include "core/filters/state_io.h"

namespace locd {

StatusOr<std::unique_ptr<Estimator>> Qekf::Create(std::shared_ptr<const SiteMap> map, const DeviceConfig& cfg) {
  LOCD_RETURN_IF_ERROR(ValidateRfidSetup(map.get(), cfg));
  LOCD_ASSIGN_OR_RETURN(DetectionRegion region, DetectionRegion::Create(cfg.reader));
  return std::unique_ptr<Estimator>(new Qekf(std::move(map), cfg, region));
}

std::unique_ptr<Estimator> Qekf::Clone() const { return std::unique_ptr<Estimator>(new Qekf(*this)); }

void Qekf::DoSaveState(ByteWriter& w) const {
  RfidKalmanFilter::DoSaveState(w);
  w.I64(stats_.updates);
  w.I64(stats_.tag_updates);
}

Status Qekf::DoLoadState(ByteReader& r) {
  LOCD_RETURN_IF_ERROR(RfidKalmanFilter::DoLoadState(r));
  ReadCounter(r, &stats_.updates, "stats.updates");
  ReadCounter(r, &stats_.tag_updates, "stats.tag_updates");
  return r.status();
}

Status Qekf::AdoptState(Estimator& loaded) {
  LOCD_RETURN_IF_ERROR(CheckAdoptable(typeid(Qekf), loaded));
  *this = static_cast<Qekf&>(loaded);
  return Status::Ok();
}

Status Qekf::Update(double t, const RfidScan& z) {
  constexpr int kMaxRows = 2 * kMaxTags;
  using MatH = Eigen::Matrix<double, Eigen::Dynamic, 3, 0, kMaxRows, 3>;
  using MatS = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, 0, kMaxRows, kMaxRows>;
  using VecM = Eigen::Matrix<double, Eigen::Dynamic, 1, 0, kMaxRows, 1>;
  TagIndex used[kMaxTags];
  int n = 0;
  for (TagIndex i : z.tags) {
    if (n == kMaxTags) break;
    if (!region_.Contains(region_.h(x_, map_->tag(i).pos))) used[n++] = i;  // z^ not in A
  }
  if (n == 0) return Status::Ok();
  const int m = 2 * n;
  MatH H(m, 3);
  VecM r(m);
  MatS S = MatS::Zero(m, m);
  for (int k = 0; k < n; ++k) {
    const Vec2& t = map_->tag(used[k]).pos;
    H.middleRows<2>(2 * k) = region_.dh_dx(x_, t);
    r.segment<2>(2 * k) = fit_.mu() - region_.h(x_, t);                 // eq. 11 innovation
    S.block<2, 2>(2 * k, 2 * k) = TagR(used[k]) + fit_.Sigma();          // V (R + Sigma) V^T
  }
  const MatS Rq = S;
  const MatH HP = H * P_;
  S += HP * H.transpose();                                               // eq. 10
  Eigen::LDLT<MatS> ldlt(S);
  if (ldlt.info() != Eigen::Success || !(ldlt.vectorD().array() > 0).all())
    return Diverge("quantized update", Status::Internal("innovation covariance is not positive definite"));
  const MatH Kt = ldlt.solve(HP);  // K^T = S^-1 H P
  const Eigen::Matrix<double, 3, Eigen::Dynamic, 0, 3, kMaxRows> K = Kt.transpose();
  const Vec3 x = x_ + K * r;                                             // eq. 11
  const Mat3 IKH = Mat3::Identity() - K * H;
  const Mat3 P = IKH * P_ * IKH.transpose() + K * Rq * K.transpose();    // eq. 12 (Joseph form)
  LOCD_RETURN_IF_ERROR(CommitState(x, P, "quantized update"));
  ++stats_.updates;
  stats_.tag_updates += n;
  return Status::Ok();
}

}  // namespace locd
