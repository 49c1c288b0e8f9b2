# The coordinator: one run, as a Job that is never retried (backoffLimit 0: a failed run is
# reported, not looped). It waits up to 10 minutes for the router, saying so, and writes its
# results into the PersistentVolumeClaim `results`. Change the run with a kustomize patch of
# `args` (everything before --connect is `coordinator run`'s options). SIGTERM (kubectl delete)
# finishes the generation under way and writes the current front.
apiVersion: batch/v1
kind: Job
metadata:
  name: coordinator
  labels:
    app.kubernetes.io/name: coordinator
    app.kubernetes.io/part-of: suspension-opt
spec:
  backoffLimit: 0
  template:
    metadata:
      labels:
        app.kubernetes.io/name: coordinator
        app.kubernetes.io/part-of: suspension-opt
    spec:
      restartPolicy: Never
      automountServiceAccountToken: false
      terminationGracePeriodSeconds: 60
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
        fsGroup: 10001
        seccompProfile:
          type: RuntimeDefault
      containers:
        - name: coordinator
          image: suspension-opt/coordinator:local
          imagePullPolicy: IfNotPresent
          args: ["run", "--out", "/out", "--connect", "tls/router:7447", "--zenoh-config", "/etc/zenoh/client.json5"]
          env:
            - name: RUST_LOG
              value: info,zenoh=error
            - name: COORDINATOR_WAIT_FOR_ROUTER_S
              value: "600"
          resources:
            requests:
              cpu: 500m
              memory: 256Mi
            limits:
              cpu: "2"
              memory: 1Gi
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities:
              drop: ["ALL"]
          volumeMounts:
            - name: results
              mountPath: /out
            - name: secrets
              mountPath: /run/secrets
              readOnly: true
            - name: config
              mountPath: /etc/zenoh
              readOnly: true
            - name: tmp
              mountPath: /tmp
      volumes:
        - name: results
          persistentVolumeClaim:
            claimName: results
        - name: secrets
          projected:
            defaultMode: 0440
            sources:
              - secret:
                  name: bus-ca
              - secret:
                  name: coordinator-tls
        - name: config
          configMap:
            name: zenoh-config
            items:
              - key: client.json5
                path: client.json5
        - name: tmp
          emptyDir:
            sizeLimit: 64Mi
