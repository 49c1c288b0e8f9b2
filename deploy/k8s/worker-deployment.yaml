# Workers: stateless, one per pod, as many as the HorizontalPodAutoscaler (worker-hpa.yaml) or
# `kubectl -n suspension-opt scale deployment/worker --replicas=N` says. Each evaluates on as many
# threads as its CPU limit (WORKER_THREADS, from the limit), so requests = limits: the scheduler
# reserves what the worker uses, and the autoscaler's utilisation is measured against it.
apiVersion: apps/v1
kind: Deployment
metadata:
  name: worker
  labels:
    app.kubernetes.io/name: worker
    app.kubernetes.io/part-of: suspension-opt
spec:
  replicas: 2
  selector:
    matchLabels:
      app.kubernetes.io/name: worker
      app.kubernetes.io/part-of: suspension-opt
  template:
    metadata:
      labels:
        app.kubernetes.io/name: worker
        app.kubernetes.io/part-of: suspension-opt
    spec:
      automountServiceAccountToken: false
      # SIGTERM: the worker stops at once (its lease goes to the others).
      terminationGracePeriodSeconds: 15
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
        fsGroup: 10001
        seccompProfile:
          type: RuntimeDefault
      containers:
        - name: worker
          image: suspension-opt/worker:local
          imagePullPolicy: IfNotPresent
          args: ["--connect", "tls/router:7447", "--zenoh-config", "/etc/zenoh/client.json5", "--threads", "$(WORKER_THREADS)"]
          env:
            - name: RUST_LOG
              value: info,zenoh=error
            - name: WORKER_THREADS
              valueFrom:
                resourceFieldRef:
                  containerName: worker
                  resource: limits.cpu
                  divisor: "1"
          # Ready when the router can be joined with this worker's certificate. No liveness probe:
          # the worker's only dependency is the router, and probing it would restart every worker
          # during a router outage; a worker that dies exits (and is restarted), one that hangs
          # loses its leases to their deadlines.
          readinessProbe:
            exec:
              command: ["/usr/local/bin/worker", "--probe", "--connect", "tls/router:7447", "--zenoh-config", "/etc/zenoh/client.json5"]
            initialDelaySeconds: 2
            periodSeconds: 10
            timeoutSeconds: 5
          resources:
            requests:
              cpu: "2"
              memory: 128Mi
            limits:
              cpu: "2"
              memory: 512Mi
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities:
              drop: ["ALL"]
          volumeMounts:
            - name: secrets
              mountPath: /run/secrets
              readOnly: true
            - name: config
              mountPath: /etc/zenoh
              readOnly: true
            - name: tmp
              mountPath: /tmp
      volumes:
        - name: secrets
          projected:
            defaultMode: 0440
            sources:
              - secret:
                  name: bus-ca
              - secret:
                  name: worker-tls
        - name: config
          configMap:
            name: zenoh-config
            items:
              - key: client.json5
                path: client.json5
        - name: tmp
          emptyDir:
            sizeLimit: 16Mi
