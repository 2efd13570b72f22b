# Where data and outputs live. Override with env vars or in a git-ignored conf/local/default.yaml.
root_dir: ${oc.env:MD4ALL_ROOT,${hydra:runtime.cwd}}
data_dir: ${oc.env:MD4ALL_DATA_DIR,${paths.root_dir}/data}
output_dir: ${oc.env:MD4ALL_OUTPUT_DIR,${paths.root_dir}/outputs}
cache_dir: ${paths.data_dir}/cache
run_dir: ${hydra:runtime.output_dir}
