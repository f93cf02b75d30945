# locctl: the CLI (apply, get, list, watch, top, set-pose, history, delete, replay, simulate, webhook, ...). `replay`
# reads locsim event logs with core/sim's reader (locd_sim_base).
add_executable(locctl)
target_sources(locctl PRIVATE
  main.cc
  commands.cc
  manage.cc
  progress.cc
  replay.cc
  simulate.cc
  webhook_commands.cc
)
target_link_libraries(locctl PRIVATE locd_client locd_sim_base locd_wifi nlohmann_json::nlohmann_json locd_warnings)
