# Only the proxy reaches the replicas' gRPC port; only pods labelled as the Prometheus scraper
# reach /metrics (it has no key). Adjust the scraper's labels to your monitoring namespace.
apiVersion: networking.k8s.io/v1
kind: NetworkPolicy
metadata:
  name: locd
  labels:
    app.kubernetes.io/name: locd
spec:
  podSelector:
    matchLabels:
      app.kubernetes.io/name: locd
  policyTypes: ["Ingress"]
  ingress:
    - from:
        - podSelector:
            matchLabels:
              app.kubernetes.io/name: locd-proxy
      ports:
        - port: 50051
    - from:
        - namespaceSelector: {}
          podSelector:
            matchLabels:
              app.kubernetes.io/name: prometheus
      ports:
        - port: 9464
