# The bearer token every RPC carries. Create it from a random value instead of committing one:
#   kubectl create secret generic funnel-token --from-literal=token="$(openssl rand -hex 24)"
# This manifest documents its shape; apply it only after replacing the value.
apiVersion: v1
kind: Secret
metadata:
  name: funnel-token
type: Opaque
stringData:
  token: REPLACE-WITH-openssl-rand-hex-24
