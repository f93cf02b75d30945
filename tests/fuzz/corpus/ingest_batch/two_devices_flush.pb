
tenants/acme/sites/dc6
agv-1À·R$	{®Gáz„?ü©ñÒMbP?ü©ñÒMb`?!-Cëâ6?
hh-1€’ôZ		{®Gáz„?
agv-1Àçû
b
T10-10 