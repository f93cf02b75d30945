# The tenant-routing proxy: nginx with nginx.conf (a ConfigMap made by kustomization.yaml).
# Stateless; two replicas behind the `locd` Service (services.yaml).
apiVersion: apps/v1
kind: Deployment
metadata:
  name: locd-proxy
  labels:
    app.kubernetes.io/name: locd-proxy
spec:
  replicas: 2
  selector:
    matchLabels:
      app.kubernetes.io/name: locd-proxy
  template:
    metadata:
      labels:
        app.kubernetes.io/name: locd-proxy
    spec:
      securityContext:
        runAsNonRoot: true
        runAsUser: 101
        runAsGroup: 101
      containers:
        - name: nginx
          image: docker.io/library/nginx:1.22
          args: ["nginx", "-c", "/etc/locd-proxy/nginx.conf", "-g", "daemon off;"]
          ports:
            - name: grpc
              containerPort: 50051
          readinessProbe:
            tcpSocket:
              port: grpc
            periodSeconds: 5
          livenessProbe:
            tcpSocket:
              port: grpc
            periodSeconds: 10
          resources:
            requests:
              cpu: 100m
              memory: 64Mi
            limits:
              cpu: "1"
              memory: 256Mi
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities:
              drop: ["ALL"]
          volumeMounts:
            - name: config
              mountPath: /etc/locd-proxy
              readOnly: true
            - name: tmp
              mountPath: /tmp
      volumes:
        - name: config
          configMap:
            name: locd-proxy
        - name: tmp
          emptyDir: {}
