
tenants/acme/sites/dc
agv-1€âÏªb
T99-99