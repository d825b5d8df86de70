/* End-to-end protection of safety-relevant frames (see pyhil/can/phsb.dbc's comment):
 * a 4-bit alive counter in the high nibble of byte dlc-2 and a CRC-8 SAE J1850
 * over the identifier and bytes 0..dlc-2 in byte dlc-1. dlc must be >= 2. */
#ifndef VCU_E2E_H
#define VCU_E2E_H

#include <stdint.h>

/* The contracts (ACSL, checked by make prove at every call in the core) state the
 * frame length each needs. */
/*@ requires 2 <= dlc <= 8 && \valid_read(data + (0 .. dlc - 1));
    assigns \nothing; */
uint8_t vcu_e2e_checksum(uint32_t id, const uint8_t *data, uint8_t dlc);
/*@ requires 2 <= dlc <= 8 && \valid_read(data + (0 .. dlc - 1));
    assigns \nothing; */
uint8_t vcu_e2e_counter(const uint8_t *data, uint8_t dlc);
/*@ requires 2 <= dlc <= 8 && \valid(data + (0 .. dlc - 1));
    assigns data[dlc - 2 .. dlc - 1]; */
void vcu_e2e_seal(uint32_t id, uint8_t *data, uint8_t dlc, uint8_t counter);

#endif /* VCU_E2E_H */
