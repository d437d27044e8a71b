# Dynamixel Protocol 2.0 servos the gripper driver knows (arrc_bt/hardware/dynamixel_registers.py reads this).
# Source: the ROBOTIS e-manual control tables (the same tables ship with dynamixel-sdk as
# dynamixel_easy_sdk/control_table/*.model). Only the registers the driver touches are listed.
#
# registers: name -> [address, size in bytes, signed]. A register the model lacks is absent, and the driver
# never addresses it. Addresses below 64 are EEPROM: writable only with torque off.
# roles: which register plays each part of the driver on this model.
#   goal_effort     bounds the squeeze: Goal Current, or Goal PWM on a model without current control
#   present_effort  the load reading: Present Current, or Present Load (0.1 % of stall torque) on the MX-28
#   effort_limit    the servo's own ceiling for goal_effort: Current Limit, or PWM Limit on the MX-28
# gripping_mode: the Operating Mode the driver sets (5 = current-based position, 3 = position).
# effort_max: the largest value effort_limit accepts on this model.

models:
  XL330-M288:
    model_number: 1200
    position_range: [0, 4095]
    pulses_per_rev: 4096
    velocity_unit_rpm: 0.229
    gripping_mode: 5
    effort_max: 1750                  # 1 mA units
    registers: &x_registers
      model_number: [0, 2, false]
      firmware_version: [6, 1, false]
      id: [7, 1, false]
      baud_rate: [8, 1, false]
      operating_mode: [11, 1, false]
      pwm_limit: [36, 2, false]
      current_limit: [38, 2, false]
      max_position_limit: [48, 4, false]
      min_position_limit: [52, 4, false]
      torque_enable: [64, 1, false]
      hardware_error_status: [70, 1, false]
      goal_pwm: [100, 2, true]
      goal_current: [102, 2, true]
      profile_velocity: [112, 4, false]
      goal_position: [116, 4, true]
      moving: [122, 1, false]
      present_current: [126, 2, true]
      present_velocity: [128, 4, true]
      present_position: [132, 4, true]
      present_input_voltage: [144, 2, false]
      present_temperature: [146, 1, false]
    roles: &current_roles
      goal_effort: goal_current
      present_effort: present_current
      effort_limit: current_limit
  MX-64:
    model_number: 311
    position_range: [0, 4095]
    pulses_per_rev: 4096
    velocity_unit_rpm: 0.229
    gripping_mode: 5
    effort_max: 1941                  # 3.36 mA units
    registers: *x_registers
    roles: *current_roles
  MX-106:
    model_number: 321
    position_range: [0, 4095]
    pulses_per_rev: 4096
    velocity_unit_rpm: 0.229
    gripping_mode: 5
    effort_max: 2047                  # 3.36 mA units
    registers: *x_registers
    roles: *current_roles
  # MX-28(2.0): no Current Limit, no Goal Current, no current-based position mode, and address 126 is Present
  # Load. The squeeze is bounded by Goal PWM under PWM Limit instead.
  MX-28:
    model_number: 30
    position_range: [0, 4095]
    pulses_per_rev: 4096
    velocity_unit_rpm: 0.229
    gripping_mode: 3
    effort_max: 885                   # 0.113 % PWM units
    registers:
      model_number: [0, 2, false]
      firmware_version: [6, 1, false]
      id: [7, 1, false]
      baud_rate: [8, 1, false]
      operating_mode: [11, 1, false]
      pwm_limit: [36, 2, false]
      max_position_limit: [48, 4, false]
      min_position_limit: [52, 4, false]
      torque_enable: [64, 1, false]
      hardware_error_status: [70, 1, false]
      goal_pwm: [100, 2, true]
      profile_velocity: [112, 4, false]
      goal_position: [116, 4, true]
      moving: [122, 1, false]
      present_load: [126, 2, true]
      present_velocity: [128, 4, true]
      present_position: [132, 4, true]
      present_input_voltage: [144, 2, false]
      present_temperature: [146, 1, false]
    roles:
      goal_effort: goal_pwm
      present_effort: present_load
      effort_limit: pwm_limit

# Hardware Error Status (address 70) bits, the same on all of these models. Any of them also sets the alert
# bit (0x80) in the error byte of every status packet the servo sends, and turns its torque off; only a
# reboot clears them.
hardware_error_bits:
  0: input voltage out of range
  2: overheating
  3: motor encoder fault
  4: electrical shock (driver fault)
  5: overload (sustained load above the servo's capacity)
