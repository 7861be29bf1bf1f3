/* Generated from cauto_opt/drive/protocol.py by cauto_opt.drive.firmware.generate_header()
 * (cauto-opt firmware header --write). Do not edit: the tests compare it with a fresh generation. */
#ifndef PROTOCOL_CONSTS_H
#define PROTOCOL_CONSTS_H

#define PROTO_VERSION 2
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

#endif
