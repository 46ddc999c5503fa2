#!/usr/bin/env python3
"""Section sizes of the real-board ELFs, per memory region, against budgets.

    boards/sizes.py LLVM_SIZE BOARD ELF

Prints `llvm-size -A` of ELF, then one line per region (used / size) and
the flash total (code + constants + the images of initialised data), and
exits 1 when a budget is exceeded. The regions and budgets are the boards'
memory maps (boards/<board>/memory.x, esp-hal's esp32p4 layout).
"""
import subprocess
import sys

KIB = 1024

# region name -> (origin, length); flash sections are counted by address,
# plus the load images of the RAM sections listed under "loaded".
BOARDS = {
    "stm32h743": {
        "flash": (0x0800_0000, 2048 * KIB),
        "loaded": [".data"],
        "regions": {
            "AXI SRAM (arena, images)": (0x2400_0000, 512 * KIB),
            "SRAM1-3 (DMA buffers)": (0x3000_0000, 288 * KIB),
        },
        # The budget: static RAM outside the stack region.
        "static_budget": ("AXI SRAM + SRAM1-3", ["AXI SRAM (arena, images)", "SRAM1-3 (DMA buffers)"], 640 * KIB),
        "stack": "the whole of DTCM, 0x2000_0000, 128 KiB (cortex-m-rt's _stack_start at its top)",
    },
    "esp32p4": {
        "flash": (0x4000_0000, 4096 * KIB),
        "loaded": [".trap", ".rwtext", ".data"],
        "regions": {
            "L2MEM RAM (arena, images)": (0x4FF4_0000, 0x6DFC0),
            "L2MEM dram2 (fused RGB)": (0x4FFA_DFC0, 0x4FFB_EFC0 - 0x4FFA_DFC0),
        },
        "static_budget": None,
        "stack": "what L2MEM RAM leaves (esp-hal's .stack)",
        "runtime": "PSRAM (DMA buffers, carved at boot, not in the ELF): 2 x 64000 + 2 x 9856 = 147712 B",
    },
}


def main() -> int:
    llvm_size, board, elf = sys.argv[1:4]
    spec = BOARDS[board]
    text = subprocess.run([llvm_size, "-A", elf], check=True, capture_output=True, text=True).stdout
    sections = []
    for line in text.splitlines():
        parts = line.split()
        if len(parts) == 3 and parts[0].startswith(".") and parts[1].isdigit():
            sections.append((parts[0], int(parts[1]), int(parts[2])))
    print("\n".join(l for l in text.splitlines() if l.strip() and not l.startswith(".debug") and " 0 " not in f" {l} "))
    ok = True

    def inside(addr: int, region: tuple) -> bool:
        return region[0] <= addr < region[0] + region[1]

    flash_origin, flash_len = spec["flash"]
    flash = sum(s for n, s, a in sections if inside(a, spec["flash"]) and s > 0)
    flash += sum(s for n, s, a in sections if n in spec["loaded"])
    print(f"{board}: flash (code + rodata + data images) {flash} B = {flash / KIB:.1f} KiB of {flash_len // KIB} KiB")
    ok &= flash <= flash_len
    used = {}
    for name, region in spec["regions"].items():
        u = sum(s for n, s, a in sections if inside(a, region) and n != ".stack")
        used[name] = u
        print(f"{board}: {name} {u} B = {u / KIB:.1f} KiB of {region[1] / KIB:.1f} KiB")
        ok &= u <= region[1]
    stack = sum(s for n, s, a in sections if n == ".stack")
    print(f"{board}: stack: {spec['stack']}" + (f", {stack} B = {stack / KIB:.1f} KiB" if stack else ""))
    if spec.get("runtime"):
        print(f"{board}: {spec['runtime']}")
    if spec["static_budget"]:
        label, names, budget = spec["static_budget"]
        total = sum(used[n] for n in names)
        print(f"{board}: static RAM, {label}: {total} B = {total / KIB:.1f} KiB of {budget // KIB} KiB;"
              f" the stack may use {(budget - total) / KIB:.1f} KiB more within {budget // KIB} KiB"
              " (QEMU's mps2-an500 run of the same loop peaks at about 35 KB;"
              " the board reports its free stack every frame)")
        ok &= total <= budget
    if not ok:
        print(f"{board}: OVER BUDGET", file=sys.stderr)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
