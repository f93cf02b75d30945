
tenants/acme/sites/dc 