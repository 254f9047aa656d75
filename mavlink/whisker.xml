<?xml version="1.0"?>
<mavlink>
  <!-- whiskerd project dialect: whisker airflow sensor readings, the full airflow/force
       estimate with covariances, and simulator ground truth.
       Message ids 57400 - 57402 (range 57400 - 57499 reserved by this project). They are
       chosen to collide with no dialect shipped in the mavlink crate 0.21 (checked by the
       test tests/dialect_ids.rs) and fit MAVLink 2's 24-bit id field, so these messages are
       MAVLink 2 only. See mavlink/README.md.
       Frames: world NED, body FRD, sensor chip frame as documented per field. -->
  <include>ardupilotmega.xml</include>
  <enums>
    <enum name="WHISKER_STATUS" bitmask="true">
      <description>Status of one whisker sensor reading (bitmask).</description>
      <entry value="1" name="WHISKER_STATUS_OK">
        <description>The reading is valid and was used (no error bit below is set).</description>
      </entry>
      <entry value="2" name="WHISKER_STATUS_OUTLIER">
        <description>The reading was rejected by the outlier filter.</description>
      </entry>
      <entry value="4" name="WHISKER_STATUS_READ_ERROR">
        <description>The bus transfer failed (NACK, timeout); field values are not valid.</description>
      </entry>
      <entry value="8" name="WHISKER_STATUS_CHIP_ERROR">
        <description>The magnetometer chip reported an error in its status byte.</description>
      </entry>
      <entry value="16" name="WHISKER_STATUS_RESET_SEEN">
        <description>The chip reported a reset since the previous reading (it was re-configured).</description>
      </entry>
      <entry value="32" name="WHISKER_STATUS_SATURATED">
        <description>At least one axis is at the end of the chip's measurement range.</description>
      </entry>
      <entry value="64" name="WHISKER_STATUS_STUCK">
        <description>The data has not changed for longer than the stuck-data timeout.</description>
      </entry>
    </enum>
    <enum name="AIRFLOW_SOURCE">
      <description>Which measurement the airflow (relative wind) estimate comes from.</description>
      <entry value="0" name="AIRFLOW_SOURCE_NONE">
        <description>No airflow measurement: wind from the drag model alone (no-interaction assumption) or no estimate.</description>
      </entry>
      <entry value="1" name="AIRFLOW_SOURCE_WHISKER_MODEL">
        <description>Whisker readings through the physical whisker model.</description>
      </entry>
      <entry value="2" name="AIRFLOW_SOURCE_LSTM">
        <description>Whisker readings through the learned (LSTM) airflow model.</description>
      </entry>
    </enum>
    <enum name="AIRFLOW_HEALTH" bitmask="true">
      <description>Health of the airflow / force estimator (bitmask).</description>
      <entry value="1" name="AIRFLOW_HEALTH_FILTER_OK">
        <description>The filter is initialised and its state and covariance are finite.</description>
      </entry>
      <entry value="2" name="AIRFLOW_HEALTH_ODOMETRY_STALE">
        <description>No odometry (attitude, velocity) within the configured timeout.</description>
      </entry>
      <entry value="4" name="AIRFLOW_HEALTH_MOTORS_STALE">
        <description>No motor outputs within the configured timeout.</description>
      </entry>
      <entry value="8" name="AIRFLOW_HEALTH_WIND_TOUCH_NOT_SEPARABLE">
        <description>Wind and interaction force cannot be told apart (no valid airflow measurement).</description>
      </entry>
      <entry value="16" name="AIRFLOW_HEALTH_RESET">
        <description>The filter was reset since the previous AIRFLOW_ESTIMATE.</description>
      </entry>
      <entry value="32" name="AIRFLOW_HEALTH_CONTACT_DETECTED">
        <description>An interaction force above the configured threshold is detected with confidence.</description>
      </entry>
      <entry value="64" name="AIRFLOW_HEALTH_IMU_STALE">
        <description>No IMU data within the configured timeout.</description>
      </entry>
      <entry value="128" name="AIRFLOW_HEALTH_WHISKERS_STALE">
        <description>No whisker readings within the configured timeout.</description>
      </entry>
      <entry value="256" name="AIRFLOW_HEALTH_SENSOR_0_FAILED">
        <description>Whisker sensor 0 failed (read errors, stuck or consistently rejected).</description>
      </entry>
      <entry value="512" name="AIRFLOW_HEALTH_SENSOR_1_FAILED">
        <description>Whisker sensor 1 failed.</description>
      </entry>
      <entry value="1024" name="AIRFLOW_HEALTH_SENSOR_2_FAILED">
        <description>Whisker sensor 2 failed.</description>
      </entry>
      <entry value="2048" name="AIRFLOW_HEALTH_SENSOR_3_FAILED">
        <description>Whisker sensor 3 failed.</description>
      </entry>
      <entry value="4096" name="AIRFLOW_HEALTH_SENSOR_4_FAILED">
        <description>Whisker sensor 4 failed.</description>
      </entry>
      <entry value="8192" name="AIRFLOW_HEALTH_SENSOR_5_FAILED">
        <description>Whisker sensor 5 failed.</description>
      </entry>
      <entry value="16384" name="AIRFLOW_HEALTH_SENSOR_6_FAILED">
        <description>Whisker sensor 6 failed.</description>
      </entry>
      <entry value="32768" name="AIRFLOW_HEALTH_SENSOR_7_FAILED">
        <description>Whisker sensor 7 failed.</description>
      </entry>
      <entry value="65536" name="AIRFLOW_HEALTH_ON_GROUND">
        <description>The vehicle is on the ground: the ground's support force is not drag, so the wind is held and the interaction force carries the support. Not an estimate of the air.</description>
      </entry>
      <entry value="131072" name="AIRFLOW_HEALTH_LATE">
        <description>The estimate is older than the output delay allows when published (its inputs were interrupted): not fresh.</description>
      </entry>
    </enum>
  </enums>
  <messages>
    <message id="57400" name="WHISKER_RAW">
      <description>One whisker sensor reading: the magnetic field at the magnetometer chip, in the chip's own axes, before any calibration. Sent by a sensor bridge (whisker source "mavlink") and recorded by whiskerd for every reading. whiskerd dialect, id 57400 (MAVLink 2 only).</description>
      <field type="uint64_t" name="time_usec" units="us">Sample time (UNIX epoch or time since system boot, as the sender's other messages).</field>
      <field type="uint8_t" name="sensor_id" instance="true">Whisker sensor index (0-based, as in the vehicle configuration).</field>
      <field type="uint8_t" name="status" enum="WHISKER_STATUS" display="bitmask">Reading status.</field>
      <field type="float" name="bx" units="uT">Magnetic field, chip x axis.</field>
      <field type="float" name="by" units="uT">Magnetic field, chip y axis.</field>
      <field type="float" name="bz" units="uT">Magnetic field, chip z axis.</field>
      <field type="float" name="temperature" units="degC">Chip temperature, NaN if not measured.</field>
    </message>
    <message id="57401" name="AIRFLOW_ESTIMATE">
      <description>The full estimate of whiskerd: wind, relative airflow, aerodynamic drag and interaction (touch) force, with variances. Vectors in world NED unless said otherwise; v_air in body FRD. whiskerd dialect, id 57401 (MAVLink 2 only).</description>
      <field type="uint64_t" name="time_usec" units="us">Time of the estimate (UNIX epoch or time since system boot).</field>
      <field type="float" name="wind_n" units="m/s">Wind velocity at the vehicle, north.</field>
      <field type="float" name="wind_e" units="m/s">Wind velocity at the vehicle, east.</field>
      <field type="float" name="wind_d" units="m/s">Wind velocity at the vehicle, down.</field>
      <field type="float" name="wind_var_n" units="m^2/s^2">Variance of wind_n.</field>
      <field type="float" name="wind_var_e" units="m^2/s^2">Variance of wind_e.</field>
      <field type="float" name="wind_var_d" units="m^2/s^2">Variance of wind_d.</field>
      <field type="float" name="v_air_x" units="m/s">Airflow velocity relative to the vehicle (air minus vehicle velocity), body FRD x.</field>
      <field type="float" name="v_air_y" units="m/s">Airflow velocity relative to the vehicle, body FRD y.</field>
      <field type="float" name="v_air_z" units="m/s">Airflow velocity relative to the vehicle, body FRD z.</field>
      <field type="float" name="v_air_var_x" units="m^2/s^2">Variance of v_air_x.</field>
      <field type="float" name="v_air_var_y" units="m^2/s^2">Variance of v_air_y.</field>
      <field type="float" name="v_air_var_z" units="m^2/s^2">Variance of v_air_z.</field>
      <field type="float" name="f_drag_n" units="N">Aerodynamic drag force on the vehicle, north.</field>
      <field type="float" name="f_drag_e" units="N">Aerodynamic drag force on the vehicle, east.</field>
      <field type="float" name="f_drag_d" units="N">Aerodynamic drag force on the vehicle, down.</field>
      <field type="float" name="f_drag_var_n" units="N^2">Variance of f_drag_n.</field>
      <field type="float" name="f_drag_var_e" units="N^2">Variance of f_drag_e.</field>
      <field type="float" name="f_drag_var_d" units="N^2">Variance of f_drag_d.</field>
      <field type="float" name="f_touch_n" units="N">Interaction (touch) force on the vehicle, north.</field>
      <field type="float" name="f_touch_e" units="N">Interaction (touch) force on the vehicle, east.</field>
      <field type="float" name="f_touch_d" units="N">Interaction (touch) force on the vehicle, down.</field>
      <field type="float" name="f_touch_var_n" units="N^2">Variance of f_touch_n.</field>
      <field type="float" name="f_touch_var_e" units="N^2">Variance of f_touch_e.</field>
      <field type="float" name="f_touch_var_d" units="N^2">Variance of f_touch_d.</field>
      <field type="float" name="f_ext_n" units="N">Total external force (drag + touch), north.</field>
      <field type="float" name="f_ext_e" units="N">Total external force (drag + touch), east.</field>
      <field type="float" name="f_ext_d" units="N">Total external force (drag + touch), down.</field>
      <field type="uint8_t" name="airflow_source" enum="AIRFLOW_SOURCE">Where the airflow estimate comes from.</field>
      <field type="uint32_t" name="health" enum="AIRFLOW_HEALTH" display="bitmask">Estimator health.</field>
    </message>
    <message id="57402" name="WHISKER_SIM_TRUTH">
      <description>Ground truth of the simulated world (hil crate), for evaluating recordings. NEVER sent on a live link except by the mock autopilot of the simulator; whiskerd ignores it as an input. World NED, body FRD. whiskerd dialect, id 57402 (MAVLink 2 only).</description>
      <field type="uint64_t" name="time_usec" units="us">Simulation time (UNIX epoch of the simulated run or time since simulated boot).</field>
      <field type="float" name="wind_n" units="m/s">Wind velocity at the centre of mass, north.</field>
      <field type="float" name="wind_e" units="m/s">Wind velocity at the centre of mass, east.</field>
      <field type="float" name="wind_d" units="m/s">Wind velocity at the centre of mass, down.</field>
      <field type="float" name="v_air_x" units="m/s">Airflow relative to the vehicle at the centre of mass, body FRD x.</field>
      <field type="float" name="v_air_y" units="m/s">Airflow relative to the vehicle at the centre of mass, body FRD y.</field>
      <field type="float" name="v_air_z" units="m/s">Airflow relative to the vehicle at the centre of mass, body FRD z.</field>
      <field type="float" name="f_drag_n" units="N">Aerodynamic drag force (all terms of the truth model), north.</field>
      <field type="float" name="f_drag_e" units="N">Aerodynamic drag force, east.</field>
      <field type="float" name="f_drag_d" units="N">Aerodynamic drag force, down.</field>
      <field type="float" name="f_touch_n" units="N">Interaction (touch) force applied at the centre of mass, north.</field>
      <field type="float" name="f_touch_e" units="N">Interaction force, east.</field>
      <field type="float" name="f_touch_d" units="N">Interaction force, down.</field>
      <field type="float" name="x" units="m">Position, north.</field>
      <field type="float" name="y" units="m">Position, east.</field>
      <field type="float" name="z" units="m">Position, down.</field>
      <field type="float" name="vx" units="m/s">Velocity, north.</field>
      <field type="float" name="vy" units="m/s">Velocity, east.</field>
      <field type="float" name="vz" units="m/s">Velocity, down.</field>
      <field type="float[4]" name="q">Attitude quaternion body FRD to world NED, Hamilton convention, (w, x, y, z).</field>
      <field type="float" name="rollspeed" units="rad/s">Angular velocity, body FRD x.</field>
      <field type="float" name="pitchspeed" units="rad/s">Angular velocity, body FRD y.</field>
      <field type="float" name="yawspeed" units="rad/s">Angular velocity, body FRD z.</field>
      <field type="float" name="thrust_total" units="N">Sum of the rotor thrusts.</field>
    </message>
    <message id="57403" name="WHISKERD_TIMELINE">
      <description>Written by whiskerd into its own recording, never sent: its arrival timeline reached time_usec while no input arrived (the autopilot silent), and the estimator emitted its due (stale) estimates there. whiskerd replay advances its pipeline at each one, so a replay reproduces what was published during the silence. whiskerd dialect, id 57403 (MAVLink 2 only).</description>
      <field type="uint64_t" name="time_usec" units="us">Daemon time (UNIX epoch) of the advance.</field>
    </message>
  </messages>
</mavlink>
