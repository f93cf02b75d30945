# Voluntary disruptions (node drains, upgrades) take at most one replica at a time: only that
# replica's tenants are unavailable meanwhile (each tenant lives on exactly one replica).
apiVersion: policy/v1
kind: PodDisruptionBudget
metadata:
  name: locd
  labels:
    app.kubernetes.io/name: locd
spec:
  maxUnavailable: 1
  selector:
    matchLabels:
      app.kubernetes.io/name: locd
---
apiVersion: policy/v1
kind: PodDisruptionBudget
metadata:
  name: locd-proxy
  labels:
    app.kubernetes.io/name: locd-proxy
spec:
  minAvailable: 1
  selector:
    matchLabels:
      app.kubernetes.io/name: locd-proxy
