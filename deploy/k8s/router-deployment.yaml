# The router: zenohd 1.10.2 with deploy/zenoh/router-mtls.json5 (mutual TLS, roles by the
# certificate's common name). One replica, replaced (never two at once: two routers that do not
# know each other would split the bus).
apiVersion: apps/v1
kind: Deployment
metadata:
  name: router
  labels:
    app.kubernetes.io/name: router
    app.kubernetes.io/part-of: suspension-opt
spec:
  replicas: 1
  strategy:
    type: Recreate
  selector:
    matchLabels:
      app.kubernetes.io/name: router
      app.kubernetes.io/part-of: suspension-opt
  template:
    metadata:
      labels:
        app.kubernetes.io/name: router
        app.kubernetes.io/part-of: suspension-opt
    spec:
      automountServiceAccountToken: false
      # zenohd installs no signal handler, and a PID 1 without one ignores SIGTERM: with a shared
      # process namespace the pause container is PID 1 and SIGTERM stops zenohd at once.
      shareProcessNamespace: true
      terminationGracePeriodSeconds: 10
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
        fsGroup: 10001
        seccompProfile:
          type: RuntimeDefault
      containers:
        - name: zenohd
          image: suspension-opt/zenohd:local
          imagePullPolicy: IfNotPresent
          args: ["-c", "/etc/zenoh/router.json5"]
          env:
            - name: RUST_LOG
              value: info,zenoh=warn
          ports:
            - name: zenoh-tls
              containerPort: 7447
              protocol: TCP
          # The probes join the bus as an observer (the role that may do the least), through
          # the router's own TLS port: ready means a client can connect and authenticate.
          readinessProbe:
            exec:
              command: ["/usr/local/bin/worker", "--probe", "--connect", "tls/localhost:7447", "--zenoh-config", "/etc/zenoh/client.json5"]
            initialDelaySeconds: 2
            periodSeconds: 5
            timeoutSeconds: 5
          livenessProbe:
            exec:
              command: ["/usr/local/bin/worker", "--probe", "--connect", "tls/localhost:7447", "--zenoh-config", "/etc/zenoh/client.json5"]
            initialDelaySeconds: 10
            periodSeconds: 10
            timeoutSeconds: 5
            failureThreshold: 3
          resources:
            requests:
              cpu: 250m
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
            - name: secrets
              mountPath: /run/secrets
              readOnly: true
            - name: config
              mountPath: /etc/zenoh
              readOnly: true
            - name: tmp
              mountPath: /tmp
      volumes:
        # ca.crt, router.crt, router.key for the router; client.crt, client.key (observer) for the probes.
        - name: secrets
          projected:
            defaultMode: 0440
            sources:
              - secret:
                  name: bus-ca
              - secret:
                  name: router-tls
              - secret:
                  name: observer-tls
        - name: config
          configMap:
            name: zenoh-config
        - name: tmp
          emptyDir:
            sizeLimit: 16Mi
