# Logical frames of arcnn-hil -> messages and signals of a DBC file.
#
# A rig with other sensors needs only another DBC plus a copy of this file:
# the program always speaks the logical names below (drivers/layout.py,
# LOGICAL_FRAMES); this file says which DBC message and signals carry them.
#
#   dbc:        DBC file, relative to this file's directory
#   frames:     one entry per logical frame, all required:
#     message:  DBC message name (its ID and DLC come from the DBC; an ID can
#               be overridden in the layout config section, layout.can_ids)
#     signals:  logical signal -> DBC signal (every logical signal required)
#     counter:  DBC signal of the E2E alive counter  } both or neither; with
#     crc:      DBC signal of the 8-bit E2E CRC      } them data_id is required
#     data_id:  16-bit E2E data ID folded into the CRC (never sent)
#     period_s: nominal cycle time (defaults to the DBC's GenMsgCycleTime)
#
# DBC signals of a message that are not listed here are sent as raw 0.
dbc: two_messages_one_id.dbc

frames:
  sync:
    message: SYNC
    signals:
      sync_counter: SYNC_Counter
    counter: SYN_Counter
    crc: SYN_CRC
    data_id: 0x1080
    period_s: 1.0e-3

  position:
    message: SENSOR_POSITION
    signals:
      position_m: POS_Position
      velocity_m_s: POS_Velocity
    counter: POS_Counter
    crc: POS_CRC
    data_id: 0x1181
    period_s: 1.0e-3

  pressure:
    message: SENSOR_PRESSURE
    signals:
      p1_pa: PRS_P1
      p2_pa: PRS_P2
    counter: PRS_Counter
    crc: PRS_CRC
    data_id: 0x1182
    period_s: 1.0e-3

  valve:
    message: VALVE_COMMAND
    signals:
      valve_command_v: VLV_Command
      enable: VLV_Enable
    counter: VLV_Counter
    crc: VLV_CRC
    data_id: 0x1201
    period_s: 1.0e-3

  controller_status:
    message: CONTROLLER_STATUS
    signals:
      state: CST_State
      fault_code: CST_FaultCode
      cycle_counter: CST_CycleCounter
      timing_us: CST_JitterP99
    counter: CST_Counter
    crc: CST_CRC
    data_id: 0x1701
    period_s: 0.1

  emulator_status:
    message: EMULATOR_STATUS
    signals:
      state: EST_State
      command_age_ms: EST_CommandAge
      cycle_counter: EST_CycleCounter
    counter: EST_Counter
    crc: EST_CRC
    data_id: 0x1702
    period_s: 0.1
