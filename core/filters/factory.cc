#include "core/filters/factory.h"

#include "core/filters/cekf.h"
#include "core/filters/cekf_ht.h"
#include "core/filters/cekf_mh.h"
#include "core/filters/dead_reckoning.h"
#include "core/filters/ekf_wifi.h"
#include "core/filters/ekf_wifi_bias.h"
#include "core/filters/ekf_wifi_mh.h"
#include "core/filters/particle_filter.h"
#include "core/filters/pf_wifi.h"
#include "core/filters/qekf.h"

namespace locd {

StatusOr<std::unique_ptr<Estimator>> MakeEstimator(const DeviceConfig& cfg, std::shared_ptr<const SiteMap> map) {
  if (!map) return Status::InvalidArgument("no site map");
  const std::string& k = cfg.filter.kind;
  if (k == "odometry") return DeadReckoning::Create(std::move(map), cfg);
  if (k == "cekf") return Cekf::Create(std::move(map), cfg);
  if (k == "cekf_ht") return CekfHt::Create(std::move(map), cfg);
  if (k == "cekf_pass") return CekfHt::CreateOncePerPass(std::move(map), cfg);
  if (k == "cekf_mh") return CekfMh::Create(std::move(map), cfg);
  if (k == "qekf") return Qekf::Create(std::move(map), cfg);
  if (k == "pf") return ParticleFilter::Create(std::move(map), cfg);
  if (k == "ekf_wifi") return EkfWifi::Create(std::move(map), cfg);
  if (k == "ekf_wifi_mh") return EkfWifiMh::Create(std::move(map), cfg);
  if (k == "ekf_wifi_bias") return EkfWifiBias::Create(std::move(map), cfg);
  if (k == "pf_wifi") return PfWifi::Create(std::move(map), cfg);
  return Status::InvalidArgument("filter.kind: unknown filter kind '" + k + "'");
}

}  // namespace locd
