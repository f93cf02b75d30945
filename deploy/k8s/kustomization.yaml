# kubectl apply -k deploy/k8s   (set the image and the admin key first: docs/operations.md "Kubernetes")
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
labels:
  - pairs:
      app.kubernetes.io/part-of: locd
resources:
  - configmap.yaml
  - secret.yaml
  - statefulset.yaml
  - services.yaml
  - pdb.yaml
  - proxy.yaml
  - networkpolicy.yaml
configMapGenerator:
  - name: locd-proxy
    files:
      - nginx.conf
images:
  - name: registry.example.com/locd
    newTag: 0.1.0
