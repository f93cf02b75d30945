€€¨±ãŸçË*
tenants/acme/sites/dc 2agv-12hh-1