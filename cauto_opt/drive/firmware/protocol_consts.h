/* Generated from cauto_opt/drive/protocol.py by cauto_opt.drive.firmware.generate_header()
 * (cauto-opt firmware header --write). Do not edit: the tests compare it with a fresh generation. */
#ifndef PROTOCOL_CONSTS_H
#define PROTOCOL_CONSTS_H

#define PROTO_VERSION 3
#define PROTO_MAX_LINE_BYTES 96
#define PROTO_SEQ_MODULUS 65536UL
#define PROTO_CHECKSUM_DIGITS 2
/* every line, host's and board's, ends in <mark><hex digits> before its newline */
#define PROTO_CHECKSUM_MARK '*'
/* sequence number of an E reply to an unreadable line */
#define PROTO_SEQ_UNREADABLE (-1)
#define PROTO_BAUDRATE 115200UL
#define PROTO_PWM_HZ 50

#define PROTO_KIND_HANDSHAKE 'H'
#define PROTO_KIND_LIMITS 'L'
#define PROTO_KIND_PULSES 'P'
#define PROTO_KIND_STOP 'S'
#define PROTO_KIND_ACK 'A'
#define PROTO_KIND_ERROR 'E'

#define PROTO_ERR_CHECKSUM "CHECKSUM"
#define PROTO_ERR_PARSE "PARSE"
#define PROTO_ERR_SEQ "SEQ"
#define PROTO_ERR_RANGE "RANGE"
#define PROTO_ERR_STATE "STATE"
#define PROTO_ERR_VERSION "VERSION"

/* version 3: sensors (D lines, the handshake's <sensors> field) */
#define PROTO_KIND_SAMPLE 'D'
#define PROTO_SAMPLE_HZ 100
#define PROTO_LOADCELLS_MAX 4
#define PROTO_SENSORS_NONE "none"
#define PROTO_MPU6050_ADDRESS 0x68
#define PROTO_MPU6050_WHO_AM_I_REG 0x75
#define PROTO_MPU6050_WHO_AM_I 0x68
#define PROTO_MPU6050_ACCEL_XOUT_H 0x3B
/* register, value pairs written at boot (full scales: the host's conversions) */
#define PROTO_MPU6050_INIT { 0x6B, 0x01, 0x19, 0x04, 0x1A, 0x03, 0x1B, 0x00, 0x1C, 0x00 }
#define PROTO_INA219_ADDRESS 0x40
#define PROTO_INA219_CONFIG 0x399F
#define PROTO_INA219_CALIBRATION 4096

#endif
