# The xArm 850 controller as the hardware cell drives it (`arrc run --cell xarm`). Speed caps and the
# workspace boundary are not here: they come from robot.yaml `limits`, and the controller is fenced with them.
connect_timeout_s: 3.0          # a controller that accepts the connection but never answers is refused after this
command_timeout_s: 0.25         # each SDK call's reply deadline once connected (the SDK's own default is 2 s)
report_timeout_s: 1.5           # no report frame this long after start-up: the controller is refused
forbid_uds: true                # ignore /tmp/xarmcontroller_uds_* (the SDK would talk to that socket, whatever the IP)
expected_device_type: 12        # 12 = xArm 850 (GET_VERSION's second field)
expected_axes: 6
# Our UF850 kinematics against the controller's reported TCP pose, at connect (a wrong TCP offset refuses):
kinematics_tolerance_mm: 1.0
kinematics_tolerance_deg: 0.5
# Controller fences read back after being set; a difference beyond these refuses to run:
fence_speed_tolerance: 0.5      # mm/s for the TCP cap, deg/s for the joint cap
fence_boundary_tolerance_mm: 1.0
# Servo streaming (mode 1: the controller ignores speed arguments, so our ruckig shaping is the speed limit):
silent_after_s: 2.0             # replies timing out this long in a row: the controller stopped answering (a fault)
