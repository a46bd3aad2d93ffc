// Shared helpers of the browser end-to-end tests: start a bridge on a free
// loopback port, launch Debian's Chromium through playwright-core.
import { spawn } from 'node:child_process';
import { mkdirSync } from 'node:fs';
import path from 'node:path';
import { chromium } from 'playwright-core';

export const OUT_DIR = process.env.TCPCAL_E2E_OUT ?? path.resolve('../../target/e2e');
mkdirSync(OUT_DIR, { recursive: true });

const CHROMIUM_ARGS = [
  '--headless', '--no-sandbox', '--disable-gpu', '--disable-background-networking',
  '--disable-component-update', '--disable-sync', '--no-first-run', '--disable-dev-shm-usage',
  '--use-angle=swiftshader', '--enable-unsafe-swiftshader',
];

function required(name) {
  const v = process.env[name];
  if (!v) throw new Error(`${name} is not set: run the e2e tests through "cargo xtask test"`);
  return v;
}

/** Starts tcpcal-bridge on 127.0.0.1 with a free port; resolves to { url, token, proc, stop() }. */
export async function startBridge(extraArgs = [], listen = '127.0.0.1:0') {
  const token = 'e2e-operator-token';
  // The token goes through the environment, not the command line (visible in /proc).
  const proc = spawn(required('TCPCAL_BRIDGE'), [
    '--listen', listen, '--web-dir', required('TCPCAL_WEB_DIR'), ...extraArgs,
  ], { stdio: ['ignore', 'pipe', 'pipe'], env: { ...process.env, TCPCAL_TOKEN: token } });
  let log = '';
  proc.stderr.on('data', (d) => { log += d; });
  const url = await new Promise((resolve, reject) => {
    const timer = setTimeout(() => reject(new Error(`bridge did not start within 20 s:\n${log}`)), 20000);
    proc.stdout.on('data', (d) => {
      log += d;
      const m = /listening on (https?:\/\/[^\s]+)/.exec(log);
      if (m) { clearTimeout(timer); resolve(m[1]); }
    });
    proc.on('exit', (code) => { clearTimeout(timer); reject(new Error(`bridge exited with ${code}:\n${log}`)); });
  });
  const stop = () => new Promise((resolve) => {
    // Already gone (exited, or killed by a test): 'exit' will not fire again.
    if (proc.exitCode !== null || proc.signalCode !== null) return resolve();
    proc.once('exit', () => resolve());
    proc.kill('SIGINT');
  });
  // With TLS, the key the browser is told to trust (--ignore-certificate-errors-spki-list).
  const spki = /TLS public key SHA-256 \(base64\): (\S+)/.exec(log)?.[1];
  return { url, token, proc, stop, log: () => log, spki };
}

/** Launches Debian's Chromium headless (never a downloaded browser). */
export async function launchBrowser(extraArgs = []) {
  return chromium.launch({
    executablePath: process.env.TCPCAL_CHROMIUM ?? '/usr/bin/chromium',
    args: [...CHROMIUM_ARGS, ...extraArgs],
    headless: true,
  });
}

/** Collects page errors so a test can assert there were none. */
export function watchErrors(page) {
  const errors = [];
  page.on('pageerror', (e) => errors.push(String(e)));
  page.on('console', (m) => { if (m.type() === 'error') errors.push(m.text()); });
  return errors;
}
