// Start the real server (the binary `cargo test` built) on a free port with a temporary store, wait until
// it is ready, and stop it with SIGTERM. Like scripts/serve-lib.sh, for the browser tests.

import { spawn } from "node:child_process";
import { mkdtempSync, rmSync, writeFileSync } from "node:fs";
import { createServer } from "node:net";
import { tmpdir } from "node:os";
import { join } from "node:path";

const BIN = process.env.TASKPLACE_BIN || new URL("../../target/debug/taskplace", import.meta.url).pathname;

function freePort() {
  return new Promise((resolve, reject) => {
    const s = createServer();
    s.once("error", reject);
    s.listen(0, "127.0.0.1", () => {
      const { port } = s.address();
      s.close(() => resolve(port));
    });
  });
}

/** `keys`: {NAME: KEY} for an --api-keys-file; `flags`: more `taskplace serve` flags. */
export async function startServer({ keys, flags = [] } = {}) {
  const dir = mkdtempSync(join(tmpdir(), "taskplace-browser-"));
  const port = await freePort();
  const args = ["serve", "--addr", `127.0.0.1:${port}`, "--database-url", `sqlite://${dir}/server.db`, ...flags];
  if (keys) {
    const file = join(dir, "keys.txt");
    writeFileSync(file, Object.entries(keys).map(([n, k]) => `${n} ${k}\n`).join(""));
    args.push("--api-keys-file", file);
  }
  const log = [];
  const base = `http://127.0.0.1:${port}`;
  let child;
  const launch = async () => {
    child = spawn(BIN, args, { stdio: ["ignore", "pipe", "pipe"], env: { ...process.env, TASKPLACE_LOG: "warn" } });
    child.stdout.on("data", (d) => log.push(String(d)));
    child.stderr.on("data", (d) => log.push(String(d)));
    const deadline = Date.now() + 60_000;
    for (;;) {
      if (child.exitCode !== null) throw new Error(`the server exited: ${log.join("")}`);
      try {
        if ((await fetch(`${base}/readyz`)).ok) return;
      } catch {
        // not listening yet
      }
      if (Date.now() > deadline) throw new Error(`the server did not become ready: ${log.join("")}`);
      await new Promise((r) => setTimeout(r, 200));
    }
  };
  const terminate = async () => {
    if (child.exitCode === null) {
      const exited = new Promise((r) => child.once("exit", r));
      child.kill("SIGTERM");
      await exited;
    }
  };
  await launch();
  return {
    base,
    log,
    /** Stop gracefully and start again on the same port and store (running jobs run again). */
    async restart() {
      await terminate();
      await launch();
    },
    async stop() {
      await terminate();
      rmSync(dir, { recursive: true, force: true });
    },
  };
}
