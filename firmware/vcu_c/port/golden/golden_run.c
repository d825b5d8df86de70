/* Golden-vector runner: the same source on the host and on the MCU.
 *
 * Input: records of VCU_GOLDEN_IN_BYTES, the fields of vcu_inputs_t in declaration
 * order, each as a little-endian 16-bit value (charge_event too). Output: per step
 * the fields of vcu_outputs_t, 16-bit little-endian except fault_flags and td_dNm
 * (32-bit), then the step's cycle count (32-bit). pyhil/tools/golden.py writes and reads both.
 */
#include "golden_run.h"

#include <stddef.h>

#include "golden_io.h"
#include "vcu_core.h"

#define IN_FIELDS            17u
#define VCU_GOLDEN_IN_BYTES  (IN_FIELDS * 2u)
#define VCU_GOLDEN_OUT_BYTES 34u
#define BLOCK                64u

static uint16_t get_u16(const uint8_t *p)
{
    return (uint16_t)((uint16_t)p[0] | (uint16_t)((uint16_t)p[1] << 8));
}

static uint8_t *put_u16(uint8_t *p, uint16_t v)
{
    p[0] = (uint8_t)(v & 0xFFu);
    p[1] = (uint8_t)(v >> 8);
    return p + 2;
}

static uint8_t *put_u32(uint8_t *p, uint32_t v)
{
    p = put_u16(p, (uint16_t)(v & 0xFFFFu));
    return put_u16(p, (uint16_t)(v >> 16));
}

static void decode_inputs(const uint8_t *p, vcu_inputs_t *in)
{
    in->valid = get_u16(p);
    in->acc_pedal_pml = get_u16(p + 2);
    in->brk_pedal_pml = get_u16(p + 4);
    in->charge_event = (uint8_t)get_u16(p + 6);
    in->veh_spd_c01kmh = get_u16(p + 8);
    in->tm_spd_rpm = (int16_t)get_u16(p + 10);
    in->eng_spd_rpm = (int16_t)get_u16(p + 12);
    in->tm_trq_mot_max_dNm = get_u16(p + 14);
    in->tm_trq_gen_max_dNm = get_u16(p + 16);
    in->isg_trq_mot_max_dNm = get_u16(p + 18);
    in->isg_trq_gen_max_dNm = get_u16(p + 20);
    in->soc_c01pct = get_u16(p + 22);
    in->p_dis_max_hW = get_u16(p + 24);
    in->p_chg_max_hW = get_u16(p + 26);
    in->tm_trq_act_dNm = (int16_t)get_u16(p + 28);
    in->isg_trq_act_dNm = (int16_t)get_u16(p + 30);
    in->eng_trq_act_dNm = (int16_t)get_u16(p + 32);
}

static void encode_outputs(const vcu_outputs_t *o, uint32_t cycles, uint8_t *p)
{
    p = put_u16(p, (uint16_t)o->tm_trq_dNm);
    p = put_u16(p, (uint16_t)o->isg_trq_dNm);
    p = put_u16(p, (uint16_t)o->eng_trq_dNm);
    p = put_u16(p, o->eng_spd_req_rpm);
    p = put_u16(p, o->brk_fric_daNm);
    p = put_u16(p, o->eng_on);
    p = put_u16(p, o->clutch_closed);
    p = put_u16(p, o->energy_mode);
    p = put_u16(p, o->work_mode);
    p = put_u16(p, o->series_sub);
    p = put_u32(p, o->fault_flags);
    p = put_u16(p, o->soc_used_c01pct);
    p = put_u32(p, (uint32_t)o->td_dNm);
    (void)put_u32(p, cycles);
}

static vcu_t vcu; /* static: no heap, and not on a small MCU stack */
static uint8_t in_buf[BLOCK * VCU_GOLDEN_IN_BYTES];
static uint8_t out_buf[BLOCK * VCU_GOLDEN_OUT_BYTES];

int32_t golden_run(const char *in_path, const char *out_path)
{
    if (golden_open(in_path, out_path) != 0) {
        golden_log("golden: cannot open the vector files\n");
        return 1;
    }
    if (vcu_init(&vcu, NULL) != VCU_OK) {
        golden_log("golden: the calibration is rejected\n");
        golden_close();
        return 1;
    }
    for (;;) {
        const uint32_t got = golden_read(in_buf, (uint32_t)sizeof in_buf);
        const uint32_t n = got / VCU_GOLDEN_IN_BYTES;
        for (uint32_t k = 0u; k < n; k++) {
            vcu_inputs_t in;
            vcu_outputs_t out;
            decode_inputs(&in_buf[k * VCU_GOLDEN_IN_BYTES], &in);
            const uint32_t c0 = golden_cycles();
            (void)vcu_step(&vcu, &in, &out); /* arguments are valid: cannot fail */
            const uint32_t c1 = golden_cycles();
            encode_outputs(&out, (c0 - c1) & 0x00FFFFFFu, &out_buf[k * VCU_GOLDEN_OUT_BYTES]);
        }
        if ((n > 0u) && (golden_write(out_buf, n * VCU_GOLDEN_OUT_BYTES) != 0)) {
            golden_log("golden: write failed\n");
            golden_close();
            return 1;
        }
        if (got < (uint32_t)sizeof in_buf) {
            break;
        }
    }
    golden_close();
    return 0;
}
