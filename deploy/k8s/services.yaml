# locd-headless: the StatefulSet's governing service (stable pod DNS names) and the target of
# Prometheus' per-pod scrapes. locd-0..2: one ClusterIP per replica, so that the proxy's
# upstreams have addresses that never change when a pod is rescheduled (nginx resolves its
# upstream names once, at start). locd: the API entry point, the tenant-routing proxy.
apiVersion: v1
kind: Service
metadata:
  name: locd-headless
  labels:
    app.kubernetes.io/name: locd
spec:
  clusterIP: None
  publishNotReadyAddresses: true
  selector:
    app.kubernetes.io/name: locd
  ports:
    - name: grpc
      port: 50051
      targetPort: grpc
    - name: metrics
      port: 9464
      targetPort: metrics
---
apiVersion: v1
kind: Service
metadata:
  name: locd-0
  labels:
    app.kubernetes.io/name: locd
spec:
  selector:
    app.kubernetes.io/name: locd
    statefulset.kubernetes.io/pod-name: locd-0
  ports:
    - name: grpc
      port: 50051
      targetPort: grpc
---
apiVersion: v1
kind: Service
metadata:
  name: locd-1
  labels:
    app.kubernetes.io/name: locd
spec:
  selector:
    app.kubernetes.io/name: locd
    statefulset.kubernetes.io/pod-name: locd-1
  ports:
    - name: grpc
      port: 50051
      targetPort: grpc
---
apiVersion: v1
kind: Service
metadata:
  name: locd-2
  labels:
    app.kubernetes.io/name: locd
spec:
  selector:
    app.kubernetes.io/name: locd
    statefulset.kubernetes.io/pod-name: locd-2
  ports:
    - name: grpc
      port: 50051
      targetPort: grpc
---
apiVersion: v1
kind: Service
metadata:
  name: locd
  labels:
    app.kubernetes.io/name: locd-proxy
spec:
  selector:
    app.kubernetes.io/name: locd-proxy
  ports:
    - name: grpc
      port: 50051
      targetPort: grpc
