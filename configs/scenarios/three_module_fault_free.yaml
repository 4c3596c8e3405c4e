# The three-module chain with non-parallel axes, fault-free (default sums of sines per module).
name: three_module_fault_free
robot: ../robots/three_module_chain.yaml
duration: 30.0
seed: 0
