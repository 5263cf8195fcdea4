/* DW1000 registers, written once from the DW1000 User Manual v2.12 (Decawave 2017), chapter 7
 * ("Register file descriptions", table 22 lists the files); v2.18 changes none of these.
 *
 * Each register file has an ID (the SPI header's 6-bit address), a length in bytes and, where it
 * has them, sub-registers at byte offsets (the header's sub-index). Both the driver (dw1000.c) and
 * the host's register-level model (hal/host/dw1000_model.c) use these names and nothing else. */
#ifndef DW1000_REGS_H
#define DW1000_REGS_H

/* -- SPI transaction header, user manual 2.2.1.2 (figures 4-6, table 2) ---------------------- */
#define DW_SPI_WRITE 0x80u      /* octet 0 bit 7: 1 = write */
#define DW_SPI_SUB_INDEX 0x40u  /* octet 0 bit 6: a sub-index octet follows */
#define DW_SPI_FILE_MASK 0x3Fu  /* octet 0 bits 5:0: register file ID */
#define DW_SPI_EXTENDED 0x80u   /* octet 1 bit 7: a third octet holds sub-index bits 14:7 */
#define DW_SPI_SUB_LOW_MASK 0x7Fu
#define DW_SPI_MAX_SUB 0x7FFFu  /* 15-bit sub-address */
#define DW_SPI_MAX_HEADER 3u

/* -- register files: ID and length (user manual 7.1, table 22) ------------------------------- */
#define DW_DEV_ID 0x00u /* 7.2.2, RO */
#define DW_DEV_ID_LEN 4u
#define DW_DEV_ID_VALUE 0xDECA0130u /* RIDTAG 0xDECA, MODEL 0x01, VER 3, REV 0 */
#define DW_EUI 0x01u /* 7.2.3, RW: loaded from OTP at power-on */
#define DW_EUI_LEN 8u
#define DW_PANADR 0x03u /* 7.2.5 */
#define DW_PANADR_LEN 4u
#define DW_SYS_CFG 0x04u /* 7.2.6, RW */
#define DW_SYS_CFG_LEN 4u
#define DW_SYS_TIME 0x06u /* 7.2.8, RO: 40-bit system time, low 9 bits always 0 */
#define DW_SYS_TIME_LEN 5u
#define DW_TX_FCTRL 0x08u /* 7.2.10, RW */
#define DW_TX_FCTRL_LEN 5u
#define DW_TX_BUFFER 0x09u /* 7.2.11, WO */
#define DW_TX_BUFFER_LEN 1024u
#define DW_DX_TIME 0x0Au /* 7.2.12, RW: delayed TX / RX time, low 9 bits ignored */
#define DW_DX_TIME_LEN 5u
#define DW_RX_FWTO 0x0Cu /* 7.2.14, RW: frame wait timeout, units of 512/499.2 MHz = 1.0256 us */
#define DW_RX_FWTO_LEN 2u
#define DW_SYS_CTRL 0x0Du /* 7.2.15, SRW */
#define DW_SYS_CTRL_LEN 4u
#define DW_SYS_MASK 0x0Eu /* 7.2.16, RW */
#define DW_SYS_MASK_LEN 4u
#define DW_SYS_STATUS 0x0Fu /* 7.2.17, SRW: write 1 to clear */
#define DW_SYS_STATUS_LEN 5u
#define DW_RX_FINFO 0x10u /* 7.2.18, ROD */
#define DW_RX_FINFO_LEN 4u
#define DW_RX_BUFFER 0x11u /* 7.2.19, ROD */
#define DW_RX_BUFFER_LEN 1024u
#define DW_RX_FQUAL 0x12u /* 7.2.20, ROD */
#define DW_RX_FQUAL_LEN 8u
#define DW_RX_TTCKI 0x13u /* 7.2.21, ROD */
#define DW_RX_TTCKI_LEN 4u
#define DW_RX_TTCKO 0x14u /* 7.2.22, ROD */
#define DW_RX_TTCKO_LEN 5u
#define DW_RX_TIME 0x15u /* 7.2.23, ROD */
#define DW_RX_TIME_LEN 14u
#define DW_TX_TIME 0x17u /* 7.2.25, RO */
#define DW_TX_TIME_LEN 10u
#define DW_TX_ANTD 0x18u /* 7.2.26, RW */
#define DW_TX_ANTD_LEN 2u
#define DW_SYS_STATE 0x19u /* 7.2.27, RO */
#define DW_SYS_STATE_LEN 5u
#define DW_TX_POWER 0x1Eu /* 7.2.31, RW */
#define DW_TX_POWER_LEN 4u
#define DW_CHAN_CTRL 0x1Fu /* 7.2.32, RW */
#define DW_CHAN_CTRL_LEN 4u
#define DW_USR_SFD 0x21u /* 7.2.34 */
#define DW_USR_SFD_LEN 41u
#define DW_AGC_CTRL 0x23u /* 7.2.36 */
#define DW_AGC_CTRL_LEN 33u
#define DW_EXT_SYNC 0x24u /* 7.2.37 */
#define DW_EXT_SYNC_LEN 12u
#define DW_ACC_MEM 0x25u /* 7.2.38, RO: the accumulator, 1016 complex taps of 2 x i16 */
#define DW_ACC_MEM_LEN 4064u
#define DW_GPIO_CTRL 0x26u /* 7.2.39 */
#define DW_GPIO_CTRL_LEN 44u
#define DW_DRX_CONF 0x27u /* 7.2.40 */
#define DW_DRX_CONF_LEN 46u
#define DW_RF_CONF 0x28u /* 7.2.41 */
#define DW_RF_CONF_LEN 58u
#define DW_TX_CAL 0x2Au /* 7.2.43 */
#define DW_TX_CAL_LEN 52u
#define DW_FS_CTRL 0x2Bu /* 7.2.44 */
#define DW_FS_CTRL_LEN 21u
#define DW_AON 0x2Cu /* 7.2.45 */
#define DW_AON_LEN 12u
#define DW_OTP_IF 0x2Du /* 7.2.46 */
#define DW_OTP_IF_LEN 18u
#define DW_LDE_IF 0x2Eu /* 7.2.47: sub-addresses up to 0x2805 */
#define DW_DIG_DIAG 0x2Fu /* 7.2.48 */
#define DW_DIG_DIAG_LEN 41u
#define DW_PMSC 0x36u /* 7.2.50 */
#define DW_PMSC_LEN 48u

/* -- sub-registers: file, offset, length ------------------------------------------------------ */
#define DW_AGC_TUNE1 0x04u /* 0x23:04, 2 bytes, 7.2.36.3 */
#define DW_AGC_TUNE2 0x0Cu /* 0x23:0C, 4 bytes, 7.2.36.5 */
#define DW_AGC_TUNE3 0x12u /* 0x23:12, 2 bytes, 7.2.36.7 */
#define DW_AGC_STAT1 0x1Eu /* 0x23:1E, 3 bytes, RO */
#define DW_DRX_TUNE0B 0x02u /* 0x27:02, 2 bytes, 7.2.40.2 */
#define DW_DRX_TUNE1A 0x04u /* 0x27:04, 2 bytes, 7.2.40.3 */
#define DW_DRX_TUNE1B 0x06u /* 0x27:06, 2 bytes, 7.2.40.4 */
#define DW_DRX_TUNE2 0x08u /* 0x27:08, 4 bytes, 7.2.40.5 */
#define DW_DRX_SFDTOC 0x20u /* 0x27:20, 2 bytes, 7.2.40.7 */
#define DW_DRX_PRETOC 0x24u /* 0x27:24, 2 bytes, 7.2.40.9 */
#define DW_DRX_TUNE4H 0x26u /* 0x27:26, 2 bytes, 7.2.40.10 */
#define DW_DRX_CAR_INT 0x28u /* 0x27:28, 3 bytes, RO */
#define DW_RXPACC_NOSAT 0x2Cu /* 0x27:2C, 2 bytes, RO, 7.2.40.11 */
#define DW_RF_RXCTRLH 0x0Bu /* 0x28:0B, 1 byte, 7.2.41.3 */
#define DW_RF_TXCTRL 0x0Cu /* 0x28:0C, 3 bytes, 7.2.41.4 */
#define DW_RF_SAR_A 0x11u /* 0x28:11, 1 byte: the SAR enable steps of user manual 6.4 */
#define DW_RF_SAR_B 0x12u /* 0x28:12, 1 byte */
#define DW_RF_STATUS 0x2Cu /* 0x28:2C, 4 bytes, RO */
#define DW_LDOTUNE 0x30u /* 0x28:30, 5 bytes */
#define DW_TC_SARC 0x00u /* 0x2A:00, 2 bytes, 7.2.43.1 */
#define DW_TC_SARL 0x03u /* 0x2A:03, 3 bytes, RO: LVBAT, LTEMP */
#define DW_TC_SARW 0x06u /* 0x2A:06, 2 bytes, RO */
#define DW_TC_PGDELAY 0x0Bu /* 0x2A:0B, 1 byte, 7.2.43.5 */
#define DW_FS_PLLCFG 0x07u /* 0x2B:07, 4 bytes, 7.2.44.3 */
#define DW_FS_PLLTUNE 0x0Bu /* 0x2B:0B, 1 byte, 7.2.44.4 */
#define DW_FS_XTALT 0x0Eu /* 0x2B:0E, 1 byte, 7.2.44.5 */
#define DW_OTP_WDAT 0x00u /* 0x2D:00, 4 bytes */
#define DW_OTP_ADDR 0x04u /* 0x2D:04, 2 bytes, 7.2.46.2 */
#define DW_OTP_CTRL 0x06u /* 0x2D:06, 2 bytes, 7.2.46.3 */
#define DW_OTP_STAT 0x08u /* 0x2D:08, 2 bytes */
#define DW_OTP_RDAT 0x0Au /* 0x2D:0A, 4 bytes, RO */
#define DW_OTP_SRDAT 0x0Eu /* 0x2D:0E, 4 bytes */
#define DW_OTP_SF 0x12u /* 0x2D:12, 1 byte */
#define DW_LDE_THRESH 0x0000u /* 0x2E:0000, 2 bytes, RO, 7.2.47.1 */
#define DW_LDE_CFG1 0x0806u /* 0x2E:0806, 1 byte, 7.2.47.2 */
#define DW_LDE_PPINDX 0x1000u /* 0x2E:1000, 2 bytes, RO */
#define DW_LDE_PPAMPL 0x1002u /* 0x2E:1002, 2 bytes, RO */
#define DW_LDE_RXANTD 0x1804u /* 0x2E:1804, 2 bytes */
#define DW_LDE_CFG2 0x1806u /* 0x2E:1806, 2 bytes, 7.2.47.6 */
#define DW_LDE_REPC 0x2804u /* 0x2E:2804, 2 bytes, 7.2.47.7 */
#define DW_PMSC_CTRL0 0x00u /* 0x36:00, 4 bytes, 7.2.50.1 */
#define DW_PMSC_CTRL1 0x04u /* 0x36:04, 4 bytes, 7.2.50.2 */
#define DW_PMSC_LEDC 0x28u /* 0x36:28, 4 bytes */

/* -- fields ------------------------------------------------------------------------------------ */
/* SYS_CFG (7.2.6) */
#define DW_SYS_CFG_HIRQ_POL (1u << 9)
#define DW_SYS_CFG_DIS_DRXB (1u << 12)
#define DW_SYS_CFG_RXM110K (1u << 22)
#define DW_SYS_CFG_RXWTOE (1u << 28)
#define DW_SYS_CFG_DEFAULT (DW_SYS_CFG_HIRQ_POL | DW_SYS_CFG_DIS_DRXB) /* 0x00001200 after reset */

/* TX_FCTRL (7.2.10): TFLEN 6:0, TXBR 14:13, TR 15, TXPRF 17:16, TXPSR 19:18, PE 21:20 */
#define DW_TX_FCTRL_TXBR_SHIFT 13u
#define DW_TX_FCTRL_TR (1u << 15)
#define DW_TX_FCTRL_TXPRF_SHIFT 16u
#define DW_TX_FCTRL_TXPSR_SHIFT 18u /* TXPSR and PE together: a 4-bit preamble code, table 16 */
#define DW_TX_FCTRL_TFLEN_MASK 0x7Fu

/* bit rate codes of TX_FCTRL TXBR and RX_FINFO RXBR (table 17) */
#define DW_BR_110K 0u
#define DW_BR_850K 1u
#define DW_BR_6M8 2u
/* PRF codes of TX_FCTRL TXPRF and CHAN_CTRL RXPRF (tables 18, 24) */
#define DW_PRF_16M 1u
#define DW_PRF_64M 2u

/* SYS_CTRL (7.2.15) */
#define DW_SYS_CTRL_TXSTRT (1u << 1)
#define DW_SYS_CTRL_TXDLYS (1u << 2)
#define DW_SYS_CTRL_TRXOFF (1u << 6)
#define DW_SYS_CTRL_RXENAB (1u << 8)
#define DW_SYS_CTRL_RXDLYE (1u << 9)

/* SYS_STATUS and SYS_MASK (7.2.16, 7.2.17): the same bit positions */
#define DW_STATUS_IRQS (1u << 0)
#define DW_STATUS_TXFRS (1u << 7)
#define DW_STATUS_RXPRD (1u << 8)
#define DW_STATUS_RXSFDD (1u << 9)
#define DW_STATUS_LDEDONE (1u << 10)
#define DW_STATUS_RXPHD (1u << 11)
#define DW_STATUS_RXPHE (1u << 12)
#define DW_STATUS_RXDFR (1u << 13)
#define DW_STATUS_RXFCG (1u << 14)
#define DW_STATUS_RXFCE (1u << 15)
#define DW_STATUS_RXRFSL (1u << 16)
#define DW_STATUS_RXRFTO (1u << 17)
#define DW_STATUS_LDEERR (1u << 18)
#define DW_STATUS_RXPTO (1u << 21)
#define DW_STATUS_RXSFDTO (1u << 26)
#define DW_STATUS_HPDWARN (1u << 27)
#define DW_STATUS_AFFREJ (1u << 29)
#define DW_STATUS_TX_ALL (DW_STATUS_TXFRS | (0xFu << 4))
#define DW_STATUS_RX_ERRORS \
    (DW_STATUS_RXPHE | DW_STATUS_RXFCE | DW_STATUS_RXRFSL | DW_STATUS_RXRFTO | DW_STATUS_RXPTO | DW_STATUS_RXSFDTO | DW_STATUS_AFFREJ)
#define DW_STATUS_RX_ALL                                                                                 \
    (DW_STATUS_RXPRD | DW_STATUS_RXSFDD | DW_STATUS_LDEDONE | DW_STATUS_RXPHD | DW_STATUS_RXDFR |        \
     DW_STATUS_RXFCG | DW_STATUS_LDEERR | DW_STATUS_RX_ERRORS)

/* RX_FINFO (7.2.18): RXFLEN 6:0, RXBR 14:13, RXPRFR 17:16, RXPACC 31:20 */
#define DW_RX_FINFO_RXFLEN_MASK 0x7Fu
#define DW_RX_FINFO_RXPACC_SHIFT 20u
#define DW_RX_FINFO_RXPACC_MASK 0xFFFu

/* RX_FQUAL (7.2.20) byte offsets: STD_NOISE 0, FP_AMPL2 2, FP_AMPL3 4, CIR_PWR 6 */
#define DW_RX_FQUAL_STD_NOISE 0u
#define DW_RX_FQUAL_FP_AMPL2 2u
#define DW_RX_FQUAL_FP_AMPL3 4u
#define DW_RX_FQUAL_CIR_PWR 6u
/* RX_TIME (7.2.23) byte offsets: RX_STAMP 0 (5 bytes), FP_INDEX 5, FP_AMPL1 7, RX_RAWST 9 */
#define DW_RX_TIME_RX_STAMP 0u
#define DW_RX_TIME_FP_INDEX 5u
#define DW_RX_TIME_FP_AMPL1 7u
#define DW_RX_TIME_RX_RAWST 9u

/* CHAN_CTRL (7.2.32): TX_CHAN 3:0, RX_CHAN 7:4, DWSFD 17, RXPRF 19:18, TNSSFD 20, RNSSFD 21,
 * TX_PCODE 26:22, RX_PCODE 31:27 */
#define DW_CHAN_CTRL_RX_CHAN_SHIFT 4u
#define DW_CHAN_CTRL_DWSFD (1u << 17)
#define DW_CHAN_CTRL_RXPRF_SHIFT 18u
#define DW_CHAN_CTRL_TNSSFD (1u << 20)
#define DW_CHAN_CTRL_RNSSFD (1u << 21)
#define DW_CHAN_CTRL_TX_PCODE_SHIFT 22u
#define DW_CHAN_CTRL_RX_PCODE_SHIFT 27u

/* PMSC_CTRL0 (7.2.50.1): SYSCLKS 1:0, RXCLKS 3:2, TXCLKS 5:4, FACE 6, AMCE 15 */
#define DW_PMSC_CTRL0_RXCLKS_MASK (3u << 2)
#define DW_PMSC_CTRL0_RXCLKS_PLL (2u << 2) /* 10: force the 125 MHz PLL clock */
#define DW_PMSC_CTRL0_FACE (1u << 6)
#define DW_PMSC_CTRL0_AMCE (1u << 15)
/* LDE microcode load, user manual 2.5.5.10: PMSC_CTRL0 (low 16 bits) = 0x0301, OTP_CTRL = LDELOAD,
 * wait 150 us, PMSC_CTRL0 = 0x0200 */
#define DW_PMSC_CTRL0_LDE_LOAD 0x0301u
#define DW_PMSC_CTRL0_LDE_DONE 0x0200u
#define DW_LDE_LOAD_WAIT_US 150u
/* PMSC_CTRL1 (7.2.50.2): LDERUNE 17 (set after reset: the LDE runs on every reception) */
#define DW_PMSC_CTRL1_LDERUNE (1u << 17)

/* OTP_CTRL (7.2.46.3) */
#define DW_OTP_CTRL_OTPRDEN (1u << 0)
#define DW_OTP_CTRL_OTPREAD (1u << 1)
#define DW_OTP_CTRL_LDELOAD (1u << 15)
/* OTP memory map (user manual 6.3.2, table 10) */
#define DW_OTP_EUI_LOW 0x000u
#define DW_OTP_EUI_HIGH 0x001u
#define DW_OTP_VBAT_3V3 0x008u /* low byte: SAR LVBAT at 3.3 V, measured in production */
#define DW_OTP_TEMP_23C 0x009u /* low byte: SAR LTEMP at 23 degC */

/* TC_SARC (7.2.43.1): SAR_CTRL bit 0 starts a reading */
#define DW_TC_SARC_CTRL (1u << 0)

/* -- time ---------------------------------------------------------------------------------------
 * SYS_TIME, DX_TIME, RX_STAMP count 1/(128 x 499.2 MHz) = 15.65 ps (7.2.8): 63,897.6 per us */
#define DW_TIME_UNITS_PER_US_X10 638976u
#define DW_TIME_MASK 0xFFFFFFFFFFull /* 40 bits: wraps every 17.2 s */
#define DW_DX_TIME_IGNORED_BITS 9u   /* DX_TIME bits 8:0 are ignored (7.2.12) */
#define DW_FWTO_UNIT_NS_X10 10256u   /* RX_FWTO unit 512 / 499.2 MHz = 1025.6 ns (7.2.14) */

/* -- the accumulator, 7.2.38 ----------------------------------------------------------------- */
#define DW_ACC_TAP_BYTES 4u /* i16 real, i16 imaginary */
#define DW_ACC_TAPS_64MHZ 1016u
#define DW_ACC_TAPS_16MHZ 992u
#define DW_ACC_DUMMY_BYTES 1u /* a read of ACC_MEM returns one dummy octet first */

#endif
