# The coordinator: one replica owning one SQLite file on a persistent volume. A restart (or a
# reschedule onto another node) resumes from the file; leases of workers that kept
# heartbeating stay valid, the others expire and their jobs are queued again.
apiVersion: v1
kind: Service
metadata:
  name: funnel-coordinator
  labels: {app: funnel, role: coordinator}
spec:
  selector: {app: funnel, role: coordinator}
  ports:
    - name: grpc
      port: 50051
      targetPort: grpc
---
apiVersion: apps/v1
kind: StatefulSet
metadata:
  name: funnel-coordinator
  labels: {app: funnel, role: coordinator}
spec:
  serviceName: funnel-coordinator
  replicas: 1          # exactly one writer per results store
  selector:
    matchLabels: {app: funnel, role: coordinator}
  template:
    metadata:
      labels: {app: funnel, role: coordinator}
    spec:
      terminationGracePeriodSeconds: 30   # SIGTERM: finish calls in flight, checkpoint the WAL
      securityContext: {runAsUser: 10001, fsGroup: 10001}
      containers:
        - name: coordinator
          image: funnel:latest
          args: ["serve", "--db", "/data/funnel.db", "--listen", "0.0.0.0:50051"]
          env:
            - name: FUNNEL_TOKEN
              valueFrom: {secretKeyRef: {name: funnel-token, key: token}}
          ports:
            - {name: grpc, containerPort: 50051}
          readinessProbe:
            tcpSocket: {port: grpc}
            periodSeconds: 5
          resources:
            requests: {cpu: 250m, memory: 256Mi}
            limits: {memory: 1Gi}
          volumeMounts:
            - {name: results, mountPath: /data}
  volumeClaimTemplates:
    - metadata:
        name: results
      spec:
        accessModes: ["ReadWriteOnce"]
        resources:
          requests: {storage: 5Gi}
