<?xml version="1.0"?>
<!-- ARC: adaptive rate control for multirotors (MRAC with online inertia and mass estimation).
     Equation numbers refer to T. Hinzmann, "Adaptive Rate Control for Multirotor UAVs", ETH Zurich ASL, 2014.
     Message ids 46000-46009 are reserved for ARC (clear of every dialect pymavlink ships: see
     tests/test_protocol_dialect.py). Beside them: ESC_STATUS from upstream common.xml and
     ESC_TELEMETRY_1_TO_4 / 5_TO_8 from ardupilotmega.xml (ArduPilot's rotor speeds), on the wire as
     there. Regenerate protocol/arc_mavlink.py with
     `python -m protocol.dialect.regenerate` after editing this file. -->
<mavlink>
  <include>common.xml</include>
  <enums>
    <enum name="ARC_CONTROLLER">
      <description>Rate controller in charge (parameter ARC_CTRL).</description>
      <entry value="0" name="ARC_CONTROLLER_P">
        <description>Baseline proportional rate controller, no adaptation.</description>
      </entry>
      <entry value="1" name="ARC_CONTROLLER_MRAC">
        <description>Model reference adaptive control: adaptation law eq. 5.20, control law eq. 5.21.</description>
      </entry>
      <entry value="2" name="ARC_CONTROLLER_COMPOSITE">
        <description>Composite adaptation: tracking error and prediction error drive the estimate.</description>
      </entry>
    </enum>
    <enum name="ARC_MODIFICATION">
      <description>Robustness modification of the adaptation law (parameter ARC_MOD).</description>
      <entry value="0" name="ARC_MODIFICATION_NONE">
        <description>Plain adaptation law eq. 5.20.</description>
      </entry>
      <entry value="1" name="ARC_MODIFICATION_DEADZONE">
        <description>Dead-zone: no adaptation while the tracking error is below ARC_DZ.</description>
      </entry>
      <entry value="2" name="ARC_MODIFICATION_SIGMA">
        <description>Sigma modification: leakage towards the initial estimate, gain ARC_SIGMA.</description>
      </entry>
      <entry value="3" name="ARC_MODIFICATION_EMOD">
        <description>e-modification: leakage scaled by the tracking error norm.</description>
      </entry>
      <entry value="4" name="ARC_MODIFICATION_PROJECTION">
        <description>Projection of the estimate onto [ARC_J_MIN, ARC_J_MAX].</description>
      </entry>
    </enum>
    <enum name="ARC_AXIS" bitmask="true">
      <description>Body axes (FRD), as bits.</description>
      <entry value="1" name="ARC_AXIS_X">
        <description>Roll axis.</description>
      </entry>
      <entry value="2" name="ARC_AXIS_Y">
        <description>Pitch axis.</description>
      </entry>
      <entry value="4" name="ARC_AXIS_Z">
        <description>Yaw axis.</description>
      </entry>
    </enum>
    <enum name="ARC_MASS_MODE">
      <description>Mass estimator model (parameter MASS_MODE, thesis ch. 6).</description>
      <entry value="0" name="ARC_MASS_MODE_GENERAL">
        <description>General flight: thrust and vertical acceleration from attitude and accelerometer.</description>
      </entry>
      <entry value="1" name="ARC_MASS_MODE_HOVER">
        <description>Hover: thrust balances weight.</description>
      </entry>
    </enum>
    <enum name="ARC_MASS_FLAG" bitmask="true">
      <description>Mass estimator state.</description>
      <entry value="1" name="ARC_MASS_FLAG_LEARNING">
        <description>The estimate is being updated.</description>
      </entry>
      <entry value="2" name="ARC_MASS_FLAG_IMPLAUSIBLE">
        <description>The estimate failed the plausibility check.</description>
      </entry>
      <entry value="4" name="ARC_MASS_FLAG_FALLBACK">
        <description>The thrust feed-forward uses the fallback mass (the last plausible estimate, else the lift-off thrust over g, else MASS_INIT).</description>
      </entry>
      <entry value="8" name="ARC_MASS_FLAG_KN_CALIBRATION">
        <description>Thrust constant calibration is running.</description>
      </entry>
    </enum>
    <enum name="ARC_MONITOR_FLAG" bitmask="true">
      <description>Health monitor conditions of the onboard process.</description>
      <entry value="1" name="ARC_MONITOR_FLAG_DRIFT">
        <description>Parameter drift: the estimate moves without persistent excitation.</description>
      </entry>
      <entry value="2" name="ARC_MONITOR_FLAG_BURSTING">
        <description>Bursting: tracking error bursts after a period of low excitation.</description>
      </entry>
      <entry value="4" name="ARC_MONITOR_FLAG_ADAPTATION_FROZEN">
        <description>Adaptation is frozen (thrust gate, saturation or command).</description>
      </entry>
      <entry value="8" name="ARC_MONITOR_FLAG_MASS_IMPLAUSIBLE">
        <description>The mass estimate is implausible.</description>
      </entry>
      <entry value="16" name="ARC_MONITOR_FLAG_TORQUE_BOUND">
        <description>The torque bound of eq. 5.51 exceeds the torque the actuators can deliver. Raised only in flight once every principal moment has converged (the bound then assumes a 10 % box around the estimate; with the prior box ARC_J_MIN..ARC_J_MAX it exceeds any vehicle's rotors).</description>
      </entry>
      <entry value="32" name="ARC_MONITOR_FLAG_SATURATED">
        <description>At least one rotor command is saturated.</description>
      </entry>
      <entry value="64" name="ARC_MONITOR_FLAG_GCS_LOST">
        <description>No heartbeat from the ground station.</description>
      </entry>
      <entry value="128" name="ARC_MONITOR_FLAG_VEHICLE_LINK_LOST">
        <description>No sensor data on the vehicle link.</description>
      </entry>
    </enum>
    <enum name="ARC_INERTIA_FLAG" bitmask="true">
      <description>State of the inertia estimate (ARC_INERTIA.flags).</description>
      <entry value="1" name="ARC_INERTIA_FLAG_FROZEN_BY_MONITOR">
        <description>Adaptation frozen by the drift/bursting monitor (ARC_MON 2); resumes by itself when a new excitation starts while the vehicle tracks well, or on the calibration or reset-estimates command.</description>
      </entry>
      <entry value="2" name="ARC_INERTIA_FLAG_IMPLAUSIBLE">
        <description>Some principal moment is not physical: not positive, outside ARC_J_MIN..ARC_J_MAX, or larger than the sum of the other two.</description>
      </entry>
      <entry value="4" name="ARC_INERTIA_FLAG_ZERO">
        <description>The principal moments are all zero: the rate loop runs on the feedback alone (tau = -K e).</description>
      </entry>
      <entry value="8" name="ARC_INERTIA_FLAG_STOPPED_BY_USER">
        <description>Adaptation is off by the user's choice (P baseline controller).</description>
      </entry>
    </enum>
    <enum name="ARC_MOTOR_TAU_SOURCE">
      <description>Where the motor time constant the rate law's actuator model uses comes from (ARC_ACTUATOR.motor_tau_source).</description>
      <entry value="0" name="ARC_MOTOR_TAU_SOURCE_PARAMETER">
        <description>The parameter ARC_MOT_TAU, set explicitly (or the prior while nothing is identified yet).</description>
      </entry>
      <entry value="1" name="ARC_MOTOR_TAU_SOURCE_ESC">
        <description>Identified from the commands and the ESC telemetry's rotor speeds.</description>
      </entry>
      <entry value="2" name="ARC_MOTOR_TAU_SOURCE_RATES">
        <description>Identified from the commanded torque and the body-rate response (no ESC telemetry).</description>
      </entry>
    </enum>
    <enum name="ARC_AUTOPILOT_AXIS_FLAG" bitmask="true">
      <description>What the observer identified on one axis of a stock autopilot's vehicle (ARC_AUTOPILOT_AXIS.flags).</description>
      <entry value="1" name="ARC_AUTOPILOT_AXIS_FLAG_EFFECTIVENESS">
        <description>The control effectiveness is identified.</description>
      </entry>
      <entry value="2" name="ARC_AUTOPILOT_AXIS_FLAG_LAG">
        <description>The lag (time constant and/or delay) is identified.</description>
      </entry>
      <entry value="4" name="ARC_AUTOPILOT_AXIS_FLAG_DAMPING">
        <description>The damping is identified.</description>
      </entry>
      <entry value="8" name="ARC_AUTOPILOT_AXIS_FLAG_SUGGESTION">
        <description>A gain suggestion is offered for this axis (its ARC_AUTOPILOT_GAIN rows carry it).</description>
      </entry>
      <entry value="16" name="ARC_AUTOPILOT_AXIS_FLAG_CURRENT_CHECKED">
        <description>The closed-loop figures of the autopilot's current gains are computed (the current_* fields).</description>
      </entry>
    </enum>
    <enum name="MAV_CMD">
      <description>ARC's own commands (COMMAND_LONG), ids 46100-46109.</description>
      <entry value="46100" name="MAV_CMD_ARC_KN_CALIBRATE" hasLocation="false" isDestination="false">
        <description>Calibrate the thrust constant kn in hover with a known mass (thesis eq. 6.13): kn = m g / mean(cos(phi) cos(theta) sum n_i^2). Answered IN_PROGRESS with progress, then ACCEPTED; the result is in ARC_MASS.kn_estimate and a STATUSTEXT.</description>
        <param index="1" label="Mass" units="kg" minValue="0">Known vehicle mass (weighed).</param>
        <param index="2" label="Duration" units="s" minValue="0">Averaging time; 0: 5 s.</param>
        <param index="3" label="Apply" minValue="0" maxValue="1" increment="1">1: store the result in the parameter ARC_KN (used from then on).</param>
        <param index="4">Empty</param>
        <param index="5">Empty</param>
        <param index="6">Empty</param>
        <param index="7">Empty</param>
      </entry>
      <entry value="46101" name="MAV_CMD_ARC_RESET_ESTIMATES" hasLocation="false" isDestination="false">
        <description>Forget learned estimates and start again from the initial values (ARC_J*_INIT, MASS_INIT).</description>
        <param index="1" label="What" minValue="0" maxValue="7" increment="1">Bitmask: 1 inertia, 2 mass, 4 motor gains; 0: all.</param>
        <param index="2">Empty</param>
        <param index="3">Empty</param>
        <param index="4">Empty</param>
        <param index="5">Empty</param>
        <param index="6">Empty</param>
        <param index="7">Empty</param>
      </entry>
      <entry value="46102" name="MAV_CMD_ARC_SET_CONTROLLER" hasLocation="false" isDestination="false">
        <description>Switch the rate controller (the parameter ARC_CTRL); refused while the rotors are saturated.</description>
        <param index="1" label="Controller" minValue="0" maxValue="2" increment="1">ARC_CONTROLLER: 0 P baseline, 1 MRAC, 2 composite.</param>
        <param index="2">Empty</param>
        <param index="3">Empty</param>
        <param index="4">Empty</param>
        <param index="5">Empty</param>
        <param index="6">Empty</param>
        <param index="7">Empty</param>
      </entry>
    </enum>
  </enums>
  <messages>
    <message id="291" name="ESC_STATUS">
      <description>ESC information for higher rate streaming (as in upstream MAVLink common.xml, id 291, which the pymavlink release we use does not ship). The simulator sends it with the rotor speeds; the onboard uses measured speeds for thrust and motor-gain estimation (thesis sec. 7.2.1).</description>
      <field type="uint8_t" name="index">Index of the first ESC in this message. minValue = 0, maxValue = 60, increment = 4.</field>
      <field type="uint64_t" name="time_usec" units="us">Timestamp (UNIX Epoch time or time since system boot). The receiving end can infer timestamp format (since 1.1.1970 or since system boot) by checking for the magnitude of the number.</field>
      <field type="int32_t[4]" name="rpm" units="rpm">Reported motor RPM from each ESC (negative for reverse rotation).</field>
      <field type="float[4]" name="voltage" units="V">Voltage measured from each ESC.</field>
      <field type="float[4]" name="current" units="A">Current measured from each ESC.</field>
    </message>
    <message id="11030" name="ESC_TELEMETRY_1_TO_4">
      <description>ESC Telemetry Data for ESCs 1 to 4, matching data sent by BLHeli ESCs (as in ArduPilot's ardupilotmega.xml, id 11030: ArduPilot's rotor speeds, which the observer and the tlog reader use).</description>
      <field type="uint8_t[4]" name="temperature" units="degC">Temperature.</field>
      <field type="uint16_t[4]" name="voltage" units="cV">Voltage.</field>
      <field type="uint16_t[4]" name="current" units="cA">Current.</field>
      <field type="uint16_t[4]" name="totalcurrent" units="mAh">Total current.</field>
      <field type="uint16_t[4]" name="rpm" units="rpm">RPM (eRPM).</field>
      <field type="uint16_t[4]" name="count">count of telemetry packets received (wraps at 65535).</field>
    </message>
    <message id="11031" name="ESC_TELEMETRY_5_TO_8">
      <description>ESC Telemetry Data for ESCs 5 to 8, matching data sent by BLHeli ESCs (as in ArduPilot's ardupilotmega.xml, id 11031).</description>
      <field type="uint8_t[4]" name="temperature" units="degC">Temperature.</field>
      <field type="uint16_t[4]" name="voltage" units="cV">Voltage.</field>
      <field type="uint16_t[4]" name="current" units="cA">Current.</field>
      <field type="uint16_t[4]" name="totalcurrent" units="mAh">Total current.</field>
      <field type="uint16_t[4]" name="rpm" units="rpm">RPM (eRPM).</field>
      <field type="uint16_t[4]" name="count">count of telemetry packets received (wraps at 65535).</field>
    </message>
    <message id="46000" name="ARC_INERTIA">
      <description>Inertia estimate of the adaptive rate controller (the adapted parameter vector of eq. 5.20).</description>
      <field type="uint32_t" name="time_boot_ms" units="ms">Timestamp (time since system boot, from the vehicle link clock).</field>
      <field type="float[3]" name="inertia" units="kg.m^2">Estimated principal moments of inertia Jxx, Jyy, Jzz.</field>
      <field type="float[3]" name="products" units="kg.m^2">Estimated products of inertia Jyz, Jxz, Jxy; 0 with the 3-parameter law.</field>
      <field type="float[3]" name="excitation">Persistent-excitation measure per axis (x, y, z); larger is better excited.</field>
      <field type="uint8_t" name="converged" enum="ARC_AXIS" display="bitmask">Axes whose estimate has converged.</field>
      <field type="uint8_t" name="adapting" enum="ARC_AXIS" display="bitmask">Axes whose estimate is being adapted right now.</field>
      <field type="uint8_t" name="controller" enum="ARC_CONTROLLER">Rate controller in charge.</field>
      <field type="uint8_t" name="modification" enum="ARC_MODIFICATION">Robustness modification of the adaptation law.</field>
      <field type="uint8_t" name="param_count">Number of adapted inertia parameters: 3 (diagonal) or 6 (full tensor).</field>
      <extensions/>
      <field type="uint8_t" name="flags" enum="ARC_INERTIA_FLAG" display="bitmask">State of the estimate: frozen by a monitor, implausible, zero, stopped by the user.</field>
      <field type="uint8_t" name="physical" enum="ARC_AXIS" display="bitmask">Axes whose principal moment is physical (positive, within ARC_J_MIN..ARC_J_MAX, triangle inequality).</field>
    </message>
    <message id="46001" name="ARC_MASS">
      <description>Mass estimate (recursive least squares, thesis ch. 6).</description>
      <field type="uint32_t" name="time_boot_ms" units="ms">Timestamp (time since system boot, from the vehicle link clock).</field>
      <field type="float" name="mass" units="kg">Estimated vehicle mass.</field>
      <field type="float" name="variance" units="kg^2">Variance of the mass estimate.</field>
      <field type="float" name="kn_estimate" units="N/(rad/s)^2">Estimated rotor thrust constant kn (thrust = kn n^2).</field>
      <field type="float" name="thrust" units="N">Total thrust used by the estimator.</field>
      <field type="uint8_t" name="mode" enum="ARC_MASS_MODE">Estimator model.</field>
      <field type="uint8_t" name="flags" enum="ARC_MASS_FLAG" display="bitmask">Estimator state.</field>
    </message>
    <message id="46002" name="ARC_RATE_LOOP">
      <description>Rate loop signals: desired, reference-model and measured body rates (FRD), commanded torque and thrust.</description>
      <field type="uint32_t" name="time_boot_ms" units="ms">Timestamp (time since system boot, from the vehicle link clock).</field>
      <field type="float[3]" name="rate_des" units="rad/s">Desired body rates from the high-level controller.</field>
      <field type="float[3]" name="rate_ref" units="rad/s">Reference model body rates.</field>
      <field type="float[3]" name="rate_meas" units="rad/s">Measured body rates (gyro).</field>
      <field type="float[3]" name="torque" units="Nm">Commanded body torque (eq. 5.21).</field>
      <field type="float" name="thrust" units="N">Commanded total thrust.</field>
    </message>
    <message id="46003" name="ARC_MONITOR">
      <description>Health of the onboard process: monitor flags, torque bound and timing.</description>
      <field type="uint32_t" name="time_boot_ms" units="ms">Timestamp (time since system boot, from the vehicle link clock).</field>
      <field type="uint32_t" name="flags" enum="ARC_MONITOR_FLAG" display="bitmask">Active monitor conditions.</field>
      <field type="float" name="torque_bound" units="Nm">Conservative upper bound on the commanded torque, eq. 5.51.</field>
      <field type="float" name="torque_available" units="Nm">Torque the actuators can deliver about the weakest axis.</field>
      <field type="float" name="cycle_us_p99" units="us">99th percentile of the control cycle's computation time.</field>
      <field type="uint32_t" name="signing_rejected">Number of packets rejected for a bad or missing signature since boot.</field>
    </message>
    <message id="46004" name="ARC_ACTUATOR">
      <description>What the onboard has learnt about its actuators and the rotors' aerodynamics: the motor time constant of the actuator model, and the per-axis damping D and torque bias b of the rotational model tau = J w' + w x J w + D w + b.</description>
      <field type="uint32_t" name="time_boot_ms" units="ms">Timestamp (time since system boot, from the vehicle link clock).</field>
      <field type="float[3]" name="damping" units="Nm.s/rad">Estimated linear rate damping D per body axis (x, y, z); 0 while damping estimation is off.</field>
      <field type="float[3]" name="bias" units="Nm">Estimated constant torque bias b per body axis (x, y, z); 0 while bias estimation is off.</field>
      <field type="float" name="motor_tau" units="s">Motor time constant the rate law's actuator model uses now.</field>
      <field type="float" name="motor_tau_estimate" units="s">Latest identified motor time constant; NaN while none has been identified.</field>
      <field type="float" name="motor_tau_rel_std">Relative standard deviation of motor_tau_estimate; NaN while none has been identified.</field>
      <field type="uint8_t" name="motor_tau_source" enum="ARC_MOTOR_TAU_SOURCE">Where motor_tau comes from.</field>
      <field type="uint8_t" name="motor_tau_identified">1 while the time-constant estimator's latest fit is identified, else 0.</field>
    </message>
    <message id="46005" name="ARC_AUTOPILOT_GAIN">
      <description>One rate-controller parameter of the stock autopilot ARC observes: the autopilot's current value and ARC's suggestion. Sent for every parameter of the set in turn (index of count).</description>
      <field type="uint32_t" name="time_boot_ms" units="ms">Timestamp (time since system boot).</field>
      <field type="uint8_t" name="target_system">System id of the autopilot the parameter belongs to.</field>
      <field type="uint8_t" name="target_component">Component id of the autopilot the parameter belongs to.</field>
      <field type="char[16]" name="param_id">Parameter name as the autopilot spells it (e.g. MC_ROLLRATE_P, ATC_RAT_RLL_P).</field>
      <field type="float" name="current">The autopilot's current value, as read through the parameter protocol; NaN while not read.</field>
      <field type="float" name="suggested">ARC's suggestion; NaN when none is offered (the axis is not identified).</field>
      <field type="uint8_t" name="axis">Body axis: 0 roll, 1 pitch, 2 yaw; 255 for none.</field>
      <field type="uint8_t" name="index">Index of this parameter in the set, 0-based.</field>
      <field type="uint8_t" name="count">Number of parameters in the set.</field>
      <field type="uint8_t" name="autopilot" enum="MAV_AUTOPILOT">The autopilot's firmware (MAV_AUTOPILOT_PX4 or MAV_AUTOPILOT_ARDUPILOTMEGA).</field>
    </message>
    <message id="46006" name="ARC_AUTOPILOT_AXIS">
      <description>What the observer identified on one body axis of a stock autopilot's vehicle, and the predicted closed-loop figures of the autopilot's current rate gains and of ARC's suggestion on that model.</description>
      <field type="uint32_t" name="time_boot_ms" units="ms">Timestamp (time since system boot).</field>
      <field type="uint8_t" name="axis">Body axis: 0 roll, 1 pitch, 2 yaw.</field>
      <field type="uint8_t" name="flags" enum="ARC_AUTOPILOT_AXIS_FLAG" display="bitmask">What is identified and offered.</field>
      <field type="float" name="effectiveness" units="rad/s/s">Control effectiveness per unit normalised command; NaN while not identified.</field>
      <field type="float" name="time_constant" units="s">Lag from command to angular acceleration; NaN while not identified.</field>
      <field type="float" name="damping" units="1/s">Rate damping D/J; NaN while not identified.</field>
      <field type="float" name="r2_holdout">Held-out R^2 of the identified model (the worse half); NaN while not computed.</field>
      <field type="float" name="current_rise_time" units="s">10-90 % rise time of the rate loop with the autopilot's current gains; NaN while not computed.</field>
      <field type="float" name="current_overshoot" units="%">Overshoot with the current gains; NaN while not computed.</field>
      <field type="float" name="current_phase_margin" units="deg">Phase margin with the current gains; NaN while not computed.</field>
      <field type="float" name="suggested_rise_time" units="s">Rise time with ARC's suggestion; NaN when none is offered.</field>
      <field type="float" name="suggested_overshoot" units="%">Overshoot with ARC's suggestion; NaN when none is offered.</field>
      <field type="float" name="suggested_phase_margin" units="deg">Phase margin with ARC's suggestion; NaN when none is offered.</field>
      <field type="char[50]" name="reason">Why something is not identified or no suggestion is offered; empty when all is.</field>
    </message>
  </messages>
</mavlink>
