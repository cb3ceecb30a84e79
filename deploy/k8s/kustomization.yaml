# kubectl apply -k deploy/k8s   (after creating the funnel-token secret; see secret.yaml)
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
resources:
  - coordinator.yaml
  - workers.yaml
