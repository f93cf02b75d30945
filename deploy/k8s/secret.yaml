# The bootstrap global admin key, mounted as a file (--admin-key-file). Replace the value
# before applying, e.g.:
#   kubectl create secret generic locd-admin-key --from-literal=admin-key="$(openssl rand -hex 24)"
apiVersion: v1
kind: Secret
metadata:
  name: locd-admin-key
  labels:
    app.kubernetes.io/name: locd
type: Opaque
stringData:
  admin-key: REPLACE-ME-with-at-least-16-random-characters
