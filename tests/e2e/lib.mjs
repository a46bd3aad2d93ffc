// Shared helpers of the browser end-to-end tests: start a bridge on a free
// loopback port, launch Debian's Chromium through playwright-core.
import assert from 'node:assert/strict';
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

/**
 * Bridge arguments of a test that only waits for the twin's moves: its robot runs four times
 * as fast as real time (the page, the checks and the camera are unchanged).
 */
export const TWIN_FAST = ['--twin-speed', '4'];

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

/** GETs `url` (a bridge test hook), asserts 200 and resolves to its JSON body. */
export async function getJson(url) {
  const r = await fetch(url);
  assert.equal(r.status, 200, `GET ${url}`);
  return r.json();
}

/** A calibration result line as the page shows it in #tool-data. */
export const TOOL_DATA_LINE = /^\$TOOL_DATA\[\d+\]=\{X /;

/** Parses `$TOOL_DATA[n]={X 1.0, Y 2.0, Z 3.0, A 0.0, B 0.0, C 0.0}`. */
export function parseToolData(line) {
  const m = /^\$TOOL_DATA\[(\d+)\]=\{(.*)\}$/.exec(line.trim());
  assert.ok(m, `not a $TOOL_DATA line: ${line}`);
  const out = { n: Number(m[1]) };
  for (const part of m[2].split(',')) {
    const [k, v] = part.trim().split(/\s+/);
    assert.ok(['X', 'Y', 'Z', 'A', 'B', 'C'].includes(k), `unexpected component ${k} in ${line}`);
    out[k] = Number(v);
    assert.ok(Number.isFinite(out[k]), `component ${k} is not a number in ${line}`);
  }
  for (const k of ['X', 'Y', 'Z', 'A', 'B', 'C']) assert.ok(k in out, `missing ${k} in ${line}`);
  return out;
}

/**
 * Waits until the calibration running in `page` ends: #tool-data holds a $TOOL_DATA line or
 * #error matches `failure` (by default, the calibration failed). Resolves to { toolData,
 * error } (the test asserts which it wanted); throws, naming the run status, after
 * `timeoutMs`. With `progressMs`, logs the run status and progress every `progressMs`
 * meanwhile, so a long run shows where it is.
 */
export async function waitForResult(page, { timeoutMs, progressMs = timeoutMs, failure = /Calibration failed/ }) {
  const started = Date.now();
  const status = async () => `${await page.locator('#run-status').textContent()} ${await page.locator('#progress-text').textContent()}`;
  const patterns = [TOOL_DATA_LINE.source, failure.source, failure.flags];
  for (;;) {
    const left = timeoutMs - (Date.now() - started);
    if (left <= 0) throw new Error(`no result after ${timeoutMs} ms: ${await status()}`);
    try {
      await page.waitForFunction(([line, failed, flags]) =>
        new RegExp(line).test(document.getElementById('tool-data').textContent) ||
        new RegExp(failed, flags).test(document.getElementById('error').textContent),
      patterns, { timeout: Math.min(left, progressMs) });
      break;
    } catch (e) {
      if (e?.name !== 'TimeoutError') throw e;
      if (progressMs < timeoutMs) console.log(`# ${Math.round((Date.now() - started) / 1000)} s: ${await status()}`);
    }
  }
  return {
    toolData: await page.locator('#tool-data').textContent(),
    error: await page.locator('#error').textContent(),
  };
}
