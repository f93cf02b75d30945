
tenants/acme/sites/dc 