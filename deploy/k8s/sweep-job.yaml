# A quadtune sweep as an Indexed Job: pod I flies shard I of N and writes
# /shards/shard-I.jsonl (through a temporary file and a rename) on the
# quadtune-sweep volume (pvc.yaml). The plan comes from the ConfigMap
# quadtune-plan:
#   kubectl create configmap quadtune-plan --from-file=plan.json=scenarios/fleet.json
# N is completions and QUADTUNE_SHARDS (keep them equal); --threads and the cpu
# request and limit go together. run.sh sets all of them and then runs
# merge-job.yaml.
#
# backoffLimitPerIndex and maxFailedIndexes need Kubernetes >= 1.29 (beta and
# on by default there, GA in 1.33); podFailurePolicy is GA since 1.31.
apiVersion: batch/v1
kind: Job
metadata:
  name: quadtune-sweep
  labels:
    app.kubernetes.io/name: quadtune
    app.kubernetes.io/component: sweep
spec:
  completionMode: Indexed
  completions: 8
  parallelism: 8
  # A failed shard is retried on its own, up to twice; a shard is a pure
  # function of (plan, I, N), so a retry writes the same bytes.
  backoffLimitPerIndex: 2
  # Once more than 2 indexes have failed for good, stop the rest. The Job fails
  # if any index fails, and the merge then is not run.
  maxFailedIndexes: 2
  podFailurePolicy:
    rules:
      # Preemption, eviction, node drain: retried without counting a failure.
      - action: Ignore
        onPodConditions:
          - type: DisruptionTarget
            status: "True"
      # Exit 2 is bad input (plan, shard spec, environment): a retry of the
      # same shard would fail the same way. maxFailedIndexes then stops the Job.
      # Exit 3 (an I/O failure: a file, the volume) is retried as any other.
      - action: FailIndex
        onExitCodes:
          containerName: quadtune
          operator: In
          values: [2]
  template:
    metadata:
      labels:
        app.kubernetes.io/name: quadtune
        app.kubernetes.io/component: sweep
    spec:
      restartPolicy: Never
      # A pod still active 30 min after its start fails and its index is retried: pick
      # N so that a shard takes 5-10 min.
      activeDeadlineSeconds: 1800
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
        # Makes the volume writable for the image's user where the volume type
        # supports ownership changes (NFS does not: export it writable).
        fsGroup: 10001
      containers:
        - name: quadtune
          image: quadtune:0.1.0
          imagePullPolicy: IfNotPresent
          args:
            - sweep
            - /plan/plan.json
            - --out
            - /shards/shard-$(JOB_COMPLETION_INDEX).jsonl
            - --threads
            - "2"
          env:
            # quadtune reads I from JOB_COMPLETION_INDEX (set by the Job
            # controller) and N from here.
            - name: QUADTUNE_SHARDS
              value: "8"
          resources:
            requests:
              cpu: "2"
              memory: 256Mi
            limits:
              cpu: "2"
              memory: 1Gi
          volumeMounts:
            - name: plan
              mountPath: /plan
              readOnly: true
            - name: shards
              mountPath: /shards
      volumes:
        - name: plan
          configMap:
            name: quadtune-plan
        - name: shards
          persistentVolumeClaim:
            claimName: quadtune-sweep
