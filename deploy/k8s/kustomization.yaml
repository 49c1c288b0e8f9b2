# suspension-opt on Kubernetes: the router (zenohd, mutual TLS and roles), workers (a Deployment
# ready for the HorizontalPodAutoscaler in worker-hpa.yaml) and the coordinator (a Job writing
# into a PersistentVolumeClaim), in the namespace suspension-opt.
#   deploy/images/build.sh              # the images; load them into the cluster's nodes, or push
#                                       # them to your registry and set `images:` below
#   deploy/k8s/prepare.sh               # certificates and configurations into deploy/k8s/generated/
#   kubectl apply -k deploy/k8s
#   kubectl -n suspension-opt logs -f job/coordinator
# These files are validated against the Kubernetes schemas (deploy/test-k8s.sh), not run, here.
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
namespace: suspension-opt

resources:
  - namespace.yaml
  - router-deployment.yaml
  - router-service.yaml
  - router-networkpolicy.yaml
  - worker-deployment.yaml
  - worker-hpa.yaml
  - results-pvc.yaml
  - coordinator-job.yaml

# Images built by deploy/images/build.sh. With a registry:
#   images: [{ name: suspension-opt/worker, newName: registry.example/suspension-opt/worker, newTag: "1" }, ...]
images:
  - name: suspension-opt/zenohd
    newTag: local
  - name: suspension-opt/worker
    newTag: local
  - name: suspension-opt/coordinator
    newTag: local

# Everything secret comes from generated/ (deploy/k8s/prepare.sh; never committed). Each role's
# certificate and key is its own Secret, so each pod holds only its role's key; kustomize names
# them with a hash of their content and rewrites the references, so new certificates roll the pods.
secretGenerator:
  - name: bus-ca
    files:
      - ca.crt=generated/ca.crt
  - name: router-tls
    files:
      - router.crt=generated/router.crt
      - router.key=generated/router.key
  - name: coordinator-tls
    files:
      - client.crt=generated/coordinator.crt
      - client.key=generated/coordinator.key
  - name: worker-tls
    files:
      - client.crt=generated/worker.crt
      - client.key=generated/worker.key
  - name: observer-tls
    files:
      - client.crt=generated/observer.crt
      - client.key=generated/observer.key

# The shipped configurations, as they are (prepare.sh copies them from deploy/zenoh/).
configMapGenerator:
  - name: zenoh-config
    files:
      - router.json5=generated/router-mtls.json5
      - client.json5=generated/client-mtls.json5
