# Workers: stateless, one job at a time each. Scale with `kubectl scale deploy/funnel-worker
# --replicas=N`. On SIGTERM (scale-down, eviction) a worker gives its job back to the queue.
apiVersion: apps/v1
kind: Deployment
metadata:
  name: funnel-worker
  labels: {app: funnel, role: worker}
spec:
  replicas: 4
  selector:
    matchLabels: {app: funnel, role: worker}
  template:
    metadata:
      labels: {app: funnel, role: worker}
    spec:
      terminationGracePeriodSeconds: 20
      containers:
        - name: worker
          image: funnel:latest
          command: ["/usr/local/bin/worker"]
          args: ["run", "--coordinator", "http://funnel-coordinator:50051",
                 "--threads", "2", "--work-dir", "/work"]
          env:
            - name: FUNNEL_TOKEN
              valueFrom: {secretKeyRef: {name: funnel-token, key: token}}
          resources:
            requests: {cpu: "2", memory: 2Gi}
            limits: {cpu: "2", memory: 4Gi}
          volumeMounts:
            - {name: work, mountPath: /work}
      volumes:
        # one per pod: a job evicted mid-training starts over elsewhere; a ReadWriteMany
        # volume shared by every worker pod lets it continue from its saved training state
        - name: work
          emptyDir: {}
