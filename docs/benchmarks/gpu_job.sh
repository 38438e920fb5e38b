#!/usr/bin/env bash
# How session 9's H100 numbers were run (docs/benchmarks.md, "GPU: session 9"): on the device machine,
# from the repository root, after `../shared/tools/gpu-wheels.sh` here and with `.whl` carried:
#   call 1: BS="4096 16384" POL="mlp recgcn" PARTS="probe:20 envs:110 pol:110 scale1:200 legged:150" bash docs/benchmarks/gpu_job.sh
#   call 2: ENVS="legged18 ant" BS=4096 POL=recgcn PR="tf32 float32" PARTS="envs:100 legged:220 seeds:150" bash ...
#   call 3: RUN=/tmp/none PARTS="brax:290 seeds:170 render:70" bash ...
# (Those slots were session 9's: by session 38's H100, `envs` needs ~150 s for ant, legged6 and legged18 at
# 4096 envs, each creature's init and warm-up taking 15-55 s; a shorter slot cuts the last creature.)
# Session 10 (H200): PROF="recgcn:tf32 mlp:float32" PARTS="probe:20 egl:60 prof:330 lvm:140" bash ... (prof
# then took POLICY:PRECISION pairs). Parts added then: egl (rendering with GLVND's loaders carried in
# .whl/egl, see egl_env), prof (docs/benchmarks/profile_update.py once per line "POLICY PRECISION [JSON]"
# of PROF) and lvm (docs/benchmarks/learner_vs_micro.py at 4096 envs). Session 13 added bptt
# (docs/benchmarks/bptt_memory.py: recgcn's update with and without remat / unroll_bptt, 4096 envs,
# TF32, compiled at once and timed interleaved).
# Session 43: PROFILE_ENV=ant WARMUP=40 PROF='mlp tf32 {...the brax part's policy...}' PARTS="prof:190", once as
# it is and once with XLA_FLAGS=--xla_gpu_enable_command_buffer= (every kernel, gemms too, then maps to its
# source; HLO=1 also returns the HLO and every kernel's time).
# Each part NAME:SECONDS runs under `timeout SECONDS` (a part that outruns its slot is killed; the rows
# it finished are kept) with its output in $OUT/NAME.log; its JSON lines (those starting with '{') are
# echoed after it. Settings: BS (batch sizes of `envs`), ENVS, POL (policies of `legged`), LS (their env
# steps), PR (recgcn precisions), RUN (run directory to render), SPC (steps per call of envs), SEGBS
# (batch sizes of seg), EARGS (more flags of envs), PROF (above), STUDY/SS/SG/SARGS (the study part),
# SCSET (more --set overrides of scale1), AP (brax's --ant-precision, one run per word), JENVS/JBS (the jac part's creatures, default legged18, and
# batch size, default 4096), SEEDARGS (more flags of seeds, e.g. "--seed-envs 16 --seed-updates 200").
# One compile cache serves every part.
python3 -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --upgrade --target .pydeps .whl/*.whl && export PYTHONPATH=$PWD/.pydeps:$PWD || exit
export JAX_COMPILATION_CACHE_DIR=/tmp/jaxcache NCCL_NVLS_ENABLE=0
B="python3 -m mjx_graphrl.benchmarks"
BS=${BS:-"4096 16384"}; POL=${POL:-"mlp recgcn"}; LS=${LS:-3000000}; PR=${PR:-tf32}
JENVS=${JENVS:-legged18}; JBS=${JBS:-4096}
# The GPU image has the driver's libEGL_nvidia but none of GLVND's loaders (libEGL.so.1, libOpenGL.so.0):
# use those carried in .whl/egl (Debian's libegl1, libglvnd0, libopengl0), and name the NVIDIA vendor
# library if the image has no vendor file for it. Session 10 made .whl/egl here: `apt-get download libegl1
# libglvnd0 libopengl0 libgl1 libglx0`, `dpkg -x` each, then copied (following links) libEGL.so.1,
# libGLdispatch.so.0, libOpenGL.so.0, libGL.so.1 and libGLX.so.0 (the last two perhaps unneeded) and wrote
# 10_nvidia.json: {"file_format_version": "1.0.0", "ICD": {"library_path": "libEGL_nvidia.so.0"}}.
egl_env() {
  export LD_LIBRARY_PATH=$PWD/.whl/egl${LD_LIBRARY_PATH:+:$LD_LIBRARY_PATH} MUJOCO_GL=egl
  ls /usr/share/glvnd/egl_vendor.d/*nvidia* >/dev/null 2>&1 || export __EGL_VENDOR_LIBRARY_FILENAMES=$PWD/.whl/egl/10_nvidia.json
}
run_part() {
  case $1 in
    probe) nvidia-smi -L; nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv; python3 -c "import jax,mujoco,brax,flax,optax;print(jax.__version__,mujoco.__version__,jax.devices())"; ldconfig -p | grep -i -E 'egl|osmesa|libGL'
        # which precision a float32 matmul gets when nothing names one (Brax's networks and MJX name none)
        python3 -c "
import contextlib, jax, numpy as np
a = jax.random.normal(jax.random.PRNGKey(0), (1024, 1024)); ref = np.asarray(a, np.float64) @ np.asarray(a, np.float64)
def err(name):
  with jax.default_matmul_precision(name) if name else contextlib.nullcontext():
    return float(np.abs(np.asarray(jax.jit(lambda x: x @ x)(a)) - ref).max() / np.abs(ref).max())
print('matmul max rel error by precision:', {n or 'default': err(n) for n in (None, 'float32', 'tensorfloat32', 'bfloat16')})" ;;
    envs) $B envs --envs ${ENVS:-ant legged6 legged18} --batch-sizes $BS --steps-per-call ${SPC:-100} $EARGS --out $OUT/envs.jsonl ;;
    jac) # ant and JENVS (default legged18) at JBS envs, then JENVS again with MJX's sparse mass matrix
        for js in "ant $JENVS" "$JENVS --set jacobian=sparse"; do
          $B envs --envs $js --batch-sizes $JBS --steps-per-call ${SPC:-100} $EARGS --out $OUT/jac.jsonl; done ;;
    jacab) # JENVS alone at JBS envs, dense then sparse: the A/B without the ant, for a short slot
        for js in "$JENVS" "$JENVS --set jacobian=sparse"; do
          $B envs --envs $js --batch-sizes $JBS --steps-per-call ${SPC:-100} $EARGS --out $OUT/jac.jsonl; done ;;
    envs65k) $B envs --envs ant legged6 legged18 --batch-sizes 65536 --out $OUT/envs65k.jsonl ;;
    pol) $B policies --batch-sizes 4096 65536 --out $OUT/pol.jsonl ;;
    seg) $B policies --batch-sizes ${SEGBS:-4096} --policies recgcn --backends segment dense --out $OUT/seg.jsonl ;;
    scale1) $B scaling --devices 1 --run-root /tmp/scale --set policy.precision=tf32 compile_cache=null $SCSET --out $OUT/scale1.jsonl --plot $OUT/scale1.png; ls /tmp/scale/devices1 ;;
    legged) $B ppo --parts policies --policies $POL --legged-steps $LS --recgcn-precisions $PR --out $OUT/legged.jsonl ;;
    brax) for ap in ${AP:-float32}; do $B ppo --parts brax --ant-precision $ap --out $OUT/brax.jsonl; done ;;
    seeds) $B ppo --parts seeds $SEEDARGS --out $OUT/seeds.jsonl ;;
    breakdown) for extra in "" "--policy-set separate_critic=false" "--ppo-set num_minibatches=8"; do
        $B ppo --parts breakdown --policies recgcn --recgcn-precisions $PR $extra --out $OUT/breakdown.jsonl; done ;;
    egl) cat /etc/os-release | head -2; echo "caps=$NVIDIA_DRIVER_CAPABILITIES"; ls /usr/share/glvnd/egl_vendor.d/ 2>&1; ls /usr/lib/x86_64-linux-gnu | grep -i -E 'nvidia-(egl|gl)|EGL' ; egl_env
        python3 -m mjx_graphrl.render --untrained --env legged6 --policy recgcn --out $OUT/random.gif --steps 100 && ls -la $OUT/random.gif ;;
    prof) while read -r pol prec js; do [ -z "$js" ] && js="{}"; [ -n "$pol" ] && python3 docs/benchmarks/profile_update.py $OUT/profiles.jsonl $pol $prec "$js"; done <<< "${PROF:-recgcn tf32}" ;;
    lvm) python3 docs/benchmarks/learner_vs_micro.py 4096 ;;
    bptt) python3 docs/benchmarks/bptt_memory.py 4096 --precision tf32 --rounds 3 --out $OUT/bptt.jsonl ;;
    render) egl_env; python3 -m mjx_graphrl.render ${RUN:-/tmp/scale/devices1} --out $OUT/walk.gif --steps 200 || python3 -m mjx_graphrl.render --untrained --env legged6 --policy recgcn --out $OUT/random.gif --steps 50 ;;
    study) # STUDY at full scale (SARGS: more flags), stopped by SIGINT after SS s (what was finished is
        # kept), its results folder packed into one file (only a few files come back from $OUT). A
        # previous call's file, copied to .whl/study_$STUDY.tgz (carried), is unpacked first, so the
        # study reuses the runs that call finished. Checkpoints stay behind (legged6's whole training
        # state at 1024 envs x 5 seeds is 86 MiB with mlp, 134 MiB with recgcn, by jax.eval_shape; a
        # returned file may have 16 MiB): the locomotion study reuses finished runs from their metrics
        # alone, transfer and render from their policy/ (params and obs statistics: 3.7 MiB for recgcn
        # x 5 seeds, 0.3-0.4 MiB for mlp or gcn), packed apart so that too many of them lose only those.
        mkdir -p /tmp/studies; for f in .whl/study_$STUDY.tgz .whl/study_${STUDY}_policy.tgz; do
          [ -f $f ] && tar xzf $f -C /tmp/studies; done
        # SIGINT lets the study finish its current chunk and save; SG s later (default 30) it is killed,
        # so that the packing below still runs inside the part's slot: give the part SS + SG + ~15 s.
        timeout -s INT -k ${SG:-30} ${SS:-300} python3 -m mjx_graphrl.studies $STUDY --scale full --out /tmp/studies $SARGS
        tar czf $OUT/study_$STUDY.tgz --exclude=checkpoints --exclude=policy --exclude="*.replaced-*" -C /tmp/studies $STUDY
        (cd /tmp/studies && find $STUDY -type d -name policy -not -path "*.replaced-*" | tar czf $OUT/study_${STUDY}_policy.tgz -T -)
        ls -la $OUT/study_$STUDY*.tgz ;;
    lapack) # does this jaxlib's batched Cholesky hang on as many forced CPU devices as cores (it did on
        # 0.10.2, 2 cores: docs/benchmarks.md, "Several GPUs of one host")? Two tries of 40 s.
        c=$(nproc); for t in 1 2; do timeout 40 python3 docs/benchmarks/cpu_lapack_hang.py $((64 * c)) 2000 $c; echo "cores $c try $t rc $?"; done ;;
    *) echo "unknown part $1" ;;
  esac
}
export PROF SPC SEGBS EARGS STUDY SS SG SARGS SCSET JENVS JBS SEEDARGS AP  # (PROF holds JSON: exported, not spliced into the quoted command below)
for p in $PARTS; do
  n=${p%%:*}; s=${p##*:}; t0=$(date +%s)
  echo "=== $n (limit $s s) $(date -u +%T)"
  ( timeout -k 5 $s bash -c "$(declare -f egl_env run_part); B='$B' BS='$BS' ENVS='$ENVS' POL='$POL' LS='$LS' PR='$PR' RUN='$RUN' OUT='$OUT' run_part $n" ) > $OUT/$n.log 2>&1
  echo "=== $n rc $? in $(( $(date +%s) - t0 )) s"; grep '^{' $OUT/$n.log | cut -c1-400; tail -3 $OUT/$n.log | cut -c1-300
  # scale1's training curve, also when its time slot cut the run short (the part's own shell is gone then)
  if [ "$n" = scale1 ]; then cp /tmp/scale/devices1/metrics.csv $OUT/scale1_metrics.csv 2>/dev/null; fi
done
