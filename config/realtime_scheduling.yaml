# Real-time scheduling overlay: SCHED_FIFO for the loop thread and locked memory, the values of ros2_control's
# controller manager (thread_priority 50, lock_memory). Use after config/pantograph.yaml (and, with
# pantograph_launch, beside its real-time overlay), e.g.
#   pantograph_launch --composed --params-file config/pantograph.yaml --params-file config/realtime_scheduling.yaml
# Needs root, CAP_SYS_NICE / CAP_IPC_LOCK, or an rtprio and memlock limit (docs/ros_interface.md,
# "Real-time scheduling"); refused, each node says so in its log and runs with normal scheduling.
# Not in config/pantograph.yaml, so tests and CI run without it (one test gives it to an idle controller only):
# a SCHED_FIFO thread that cannot keep up (or spins, clock_spin_s) takes its core from every normal process on it.
/**:
  ros__parameters:
    scheduling:
      thread_priority: 50       # SCHED_FIFO priority of the loop thread (0: normal scheduling)
      lock_memory: true         # mlockall(MCL_CURRENT | MCL_FUTURE): no page fault on the loop
